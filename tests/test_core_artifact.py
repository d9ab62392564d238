"""The policy artifact: round trip, and a clear error naming the file for every defect."""

import dataclasses
import io
import os
import pickle

import numpy as np
import pytest
import torch

import csched as c
from csched import artifact


def test_round_trip_keeps_everything(tmp_path):
    torch.manual_seed(0)
    plant = dataclasses.replace(c.PlantParams(), M=0.8, f_max=5.0)
    net = c.SchedulerPolicy(hidden=(16, 8), activation="tanh")
    saved = c.save_policy(
        tmp_path / "p.pt", net, trainer={"algorithm": "cem", "seed": 3}, plant=plant
    )
    art = c.load_policy(tmp_path / "p.pt")
    assert art.sha256 == saved.sha256 and len(art.sha256) == 64
    assert art.plant == plant and art.gains == c.ControllerGains()
    assert art.trainer == {"algorithm": "cem", "seed": 3}
    assert art.policy.architecture == {
        "n_in": 5,
        "hidden": [16, 8],
        "n_out": 3,
        "activation": "tanh",
    }
    raw = torch.load(tmp_path / "p.pt", weights_only=True)
    assert raw["format"] == "csched-policy" and raw["version"] == 1
    assert raw["controllers"] == ["SM", "VF", "LQR"] and raw["observation"]["id"] == "csched-obs-v1"
    assert raw["created"] and raw["csched_version"] == c.__version__
    x = torch.randn(100, 5)
    torch.testing.assert_close(art.policy(x), net(x))
    states = c.benchmark_ics(50)
    np.testing.assert_array_equal(
        art.scheduler()(states), c.PolicyScheduler(net, plant=plant)(states)
    )


def _save_raw(path, data):
    torch.save(data, path)
    return path


def _good(tmp_path):
    return c.load_policy(c.save_policy(tmp_path / "good.pt", c.SchedulerPolicy()).path).to_dict()


def test_missing_file(tmp_path):
    with pytest.raises(c.PolicyFileError, match=r"nope\.pt: no such file"):
        c.load_policy(tmp_path / "nope.pt")


def test_truncated_file(tmp_path, policy_file):
    data = policy_file.read_bytes()
    bad = tmp_path / "cut.pt"
    bad.write_bytes(data[: len(data) // 2])
    with pytest.raises(c.PolicyFileError, match=r"cut.pt: not a readable torch file"):
        c.load_policy(bad)


def test_random_bytes(tmp_path):
    bad = tmp_path / "junk.pt"
    bad.write_bytes(np.random.default_rng(0).bytes(400))
    with pytest.raises(c.PolicyFileError, match="not a readable torch file"):
        c.load_policy(bad)


def test_text_file(tmp_path):
    bad = tmp_path / "notes.pt"
    bad.write_text("hello")
    with pytest.raises(c.PolicyFileError, match="not a readable torch file"):
        c.load_policy(bad)


class _Evil:
    def __reduce__(self):
        return (os.system, ("touch pwned",))


def test_code_running_pickle_is_refused(tmp_path):
    bad = _save_raw(tmp_path / "evil.pt", {"format": "csched-policy", "payload": _Evil()})
    with pytest.raises(c.PolicyFileError, match="could run code"):
        c.load_policy(bad)
    assert not (tmp_path / "pwned").exists()
    plain = tmp_path / "plain.pkl"
    plain.write_bytes(pickle.dumps({"a": 1}))
    with pytest.raises(c.PolicyFileError):
        c.load_policy(plain)


@pytest.mark.parametrize(
    ("mutate", "match"),
    [
        (lambda d: d.update(format="sb3-zip"), "not a csched policy"),
        (lambda d: d.update(version=99), "newer than this csched"),
        (lambda d: d.pop("state_dict"), "missing field"),
        (lambda d: d.update(controllers=["LQR", "VF", "SM"]), "controller order"),
        (lambda d: d["state_dict"].update({"net.0.weight": torch.zeros(64, 4)}), "do not match"),
        (lambda d: d["state_dict"]["net.2.bias"].fill_(float("nan")), "NaN or inf"),
        (lambda d: d.update(action_kind="force"), "needs 1 outputs"),
        (lambda d: d["architecture"].update(n_in=7), "bad architecture|inputs, not 5|do not match"),
        (lambda d: d["observation"].update(id="other"), "unknown observation map"),
    ],
)
def test_defects_are_named(tmp_path, mutate, match):
    data = _good(tmp_path)
    mutate(data)
    bad = _save_raw(tmp_path / "bad.pt", data)
    with pytest.raises(c.PolicyFileError, match=match) as err:
        c.load_policy(bad)
    assert "bad.pt" in str(err.value)


def test_not_a_dict(tmp_path):
    with pytest.raises(c.PolicyFileError, match="no dict"):
        c.load_policy(_save_raw(tmp_path / "list.pt", [1, 2, 3]))


def test_save_is_atomic_and_reports_unwritable(tmp_path):
    target = tmp_path / "p.pt"
    c.save_policy(target, c.SchedulerPolicy())
    assert [p.name for p in tmp_path.iterdir()] == ["p.pt"]
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o500)
    if os.access(ro, os.W_OK):  # root ignores permission bits
        ro = tmp_path / "p.pt" / "sub"
    with pytest.raises(c.ConfigError, match="cannot write"):
        c.save_policy(ro / "x.pt", c.SchedulerPolicy())


def test_kind_and_outputs_must_agree():
    with pytest.raises(c.ConfigError, match="needs 3 outputs"):
        artifact.PolicyArtifact(c.SchedulerPolicy(n_out=1), "index")
    with pytest.raises(c.ConfigError, match="action_kind"):
        artifact.PolicyArtifact(c.SchedulerPolicy(), "torque")


def test_artifact_dict_is_weights_only_loadable():
    buf = io.BytesIO()
    torch.save(artifact.PolicyArtifact(c.SchedulerPolicy()).to_dict(), buf)
    buf.seek(0)
    assert torch.load(buf, weights_only=True)["action_kind"] == "index"
