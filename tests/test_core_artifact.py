"""The policy artifact: round trip, digest, and a clear error naming the file and field for every defect."""

import dataclasses
import io
import os
import pickle
import threading
import zipfile

import numpy as np
import pytest
import torch
from hostile_files import (
    MODELS,
    flip_bytes,
    good_doc,
    laughs,
    save_doc,
    seal,
    write_tuple_key_bomb,
)

import csched as c
from csched import artifact, policyfile
from csched.csnn import CostToGoNet, csnn_to_dict, load_csnn, save_csnn
from csched.policyfile import content_digest


def test_round_trip_keeps_everything(tmp_path):
    torch.manual_seed(0)
    plant = dataclasses.replace(c.PlantParams(), M=0.8, f_max=5.0)
    net = c.SchedulerPolicy(hidden=(16, 8), activation="tanh")
    saved = c.save_policy(
        tmp_path / "p.pt", net, trainer={"algorithm": "cem", "seed": 3}, plant=plant
    )
    art = c.load_policy(tmp_path / "p.pt")
    assert art.sha256 == saved.sha256 and len(art.sha256) == 64
    assert art.digest == saved.digest and len(art.digest) == 64 and art.digest != art.sha256
    assert art.format_version == 2
    assert art.plant == plant and art.gains == c.ControllerGains()
    assert art.trainer == {"algorithm": "cem", "seed": 3}
    assert art.policy.architecture == {
        "n_in": 5,
        "hidden": [16, 8],
        "n_out": 3,
        "activation": "tanh",
    }
    raw = torch.load(tmp_path / "p.pt", weights_only=True)
    assert raw["format"] == "csched-policy" and raw["version"] == 2
    assert raw["digest"] == art.digest == content_digest(raw)
    assert raw["controllers"] == ["SM", "VF", "LQR"] and raw["observation"]["id"] == "csched-obs-v1"
    assert raw["created"] and raw["csched_version"] == c.__version__
    x = torch.randn(100, 5)
    torch.testing.assert_close(art.policy(x), net(x))
    states = c.benchmark_ics(50)
    np.testing.assert_array_equal(
        art.scheduler()(states), c.PolicyScheduler(net, plant=plant)(states)
    )


def test_force_policy_round_trip(force_policy_file):
    art = c.load_policy(force_policy_file)
    assert art.action_kind == "force" and art.policy.sizes[-1] == 1
    forces = art.scheduler()(c.benchmark_ics(20))
    assert np.all(np.abs(forces) <= art.plant.f_max)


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
    bad = save_doc(tmp_path / "evil.pt", {"format": "csched-policy", "payload": _Evil()})
    with pytest.raises(c.PolicyFileError, match="could run code"):
        c.load_policy(bad)
    assert not (tmp_path / "pwned").exists()
    plain = tmp_path / "plain.pkl"
    plain.write_bytes(pickle.dumps({"a": 1}))
    with pytest.raises(c.PolicyFileError, match="not torch's zip format"):
        c.load_policy(plain)


@pytest.mark.parametrize(
    ("mutate", "match"),
    [
        (lambda d: d.update(format="sb3-zip"), "not a csched policy"),
        (lambda d: d.update(version=99), "newer than this csched"),
        (lambda d: d.update(version="2"), "version: must be an integer"),
        (lambda d: d.pop("state_dict"), "missing field.*state_dict"),
        (lambda d: d.pop("digest"), "missing field.*digest"),
        (lambda d: d.update(extra=1), "unknown field.*'extra'"),
        (lambda d: d.update(controllers=["LQR", "VF", "SM"]), "controllers: controller order"),
        (lambda d: d.update(action_kind="torque"), "action_kind: must be one of index, force"),
        (lambda d: d.update(action_kind="force"), "architecture.n_out: .*needs 1 outputs"),
        (lambda d: d["architecture"].update(n_in=7), r"architecture.n_in: .*7 inputs, not 5"),
        (lambda d: d["architecture"].update(n_in=True), r"architecture.n_in: must be an integer"),
        (lambda d: d["architecture"].update(activation="gelu"), "architecture.activation"),
        (lambda d: d["architecture"].update(hidden=64), r"architecture.hidden: must be a list"),
        (lambda d: d["architecture"].update(hidden=[0, 64]), r"architecture.hidden\[0\]: .*>= 1"),
        (lambda d: d["architecture"].update(hidden=[4] * 9), "9 hidden layers"),
        (lambda d: d["architecture"].update(hidden=[5000]), r"hidden\[0\]: width 5000 is over"),
        (lambda d: d["architecture"].update(hidden=[10**400, 2]), "more than .* parameters"),
        (lambda d: d["architecture"].update(depth=3), "architecture: unknown key"),
        (lambda d: d["observation"].update(id="other"), "unknown observation map"),
        (lambda d: d["observation"].update(x_max=3.0), "observation.x_max: 3.0 differs"),
        (lambda d: d["plant"].pop("M"), "plant: missing key.*M"),
        (
            lambda d: d["plant"].update(M="heavy"),
            r"plant.M: must be a finite number from 0.001 to 1000",
        ),
        (lambda d: d["plant"].update(theta_fail=4.0), r"plant.theta_fail: must be .* to 3.14159"),
        (lambda d: d["plant"].update(substeps=1000, dt=0.01), r"plant: .*control period"),
        (lambda d: d["gains"].update(lqr=[1.0, 2.0]), r"gains.lqr: must be a list of 4"),
        (lambda d: d["gains"].update(sm_phi=0.0), r"gains.sm_phi: must be"),
        (lambda d: d.update(hysteresis=-0.1), r"hysteresis: must be a finite number from 0 to 100"),
        (lambda d: d.update(hysteresis=float("nan")), r"hysteresis: must be a finite number"),
        (lambda d: d.update(hysteresis=True), r"hysteresis: must be a finite number"),
        (lambda d: d.update(hysteresis="0.25"), r"hysteresis: must be"),
        (
            lambda d: d.update(hysteresis=101.0),
            r"hysteresis: must be a finite number from 0 to 100",
        ),
        (lambda d: d.update(created="x" * 65), "created: must be a string of at most 64"),
        (lambda d: d["trainer"].update(note="x" * 5000), r"trainer.note: a string of 5000"),
        (lambda d: d["trainer"].update(deep=laughs(9, 1)), "nested deeper than 8"),
        (lambda d: d["trainer"].update(laughs=laughs(5, 8)), "billion laughs"),
        (lambda d: d["trainer"].update(big=[0] * 20_000), "more than 10000 values"),
        (lambda d: d["trainer"].update(t=torch.zeros(2)), "trainer.t: holds a Tensor"),
        (lambda d: d["trainer"].update(n=2**70), "trainer.n: an integer beyond 64 bits"),
        (lambda d: d["trainer"].update({"3": {1: 2}}), "keys are strings"),
        (lambda d: d["state_dict"].update({"net.0.weight": torch.zeros(64, 4)}), "do not match"),
        (lambda d: d["state_dict"].pop("net.4.bias"), r"state_dict: .*missing net.4.bias"),
        (lambda d: d["state_dict"].update(extra=torch.zeros(1)), r"state_dict: .*unexpected"),
        (lambda d: d["state_dict"]["net.2.bias"].fill_(float("nan")), "NaN or inf"),
        (lambda d: d["state_dict"].update({"net.2.bias": [0.0] * 64}), "must be a tensor"),
        (lambda d: d["state_dict"].update({"net.2.bias": torch.zeros(64).double()}), "float64"),
        (lambda d: d["state_dict"].update({"net.2.bias": torch.zeros(64).to_sparse()}), "dense"),
        (
            lambda d: d["state_dict"].update({"net.0.weight": torch.zeros(1).expand(64, 5)}),
            None,  # a stride-0 view of the right shape is just a tensor: it loads
        ),
    ],
)
def test_defects_are_named(tmp_path, mutate, match):
    data = _good(tmp_path)
    mutate(data)
    bad = save_doc(tmp_path / "bad.pt", seal(data))
    if match is None:
        assert c.load_policy(bad).policy.net[0].weight.abs().sum() == 0
        return
    with pytest.raises(c.PolicyFileError, match=match) as err:
        c.load_policy(bad)
    assert "bad.pt: " in str(err.value) and "\n" not in str(err.value)


def test_a_tuple_key_billion_laughs_is_refused_before_unpickling(tmp_path):
    bomb = write_tuple_key_bomb(tmp_path)
    with pytest.raises(c.PolicyFileError, match="expands to more than 100000 items"):
        c.load_policy(bomb)
    small = write_tuple_key_bomb(tmp_path, depth=3)  # 4**3 items: harmless, so torch reads it
    with pytest.raises(c.PolicyFileError, match="not a csched policy"):
        c.load_policy(small)


def test_not_a_dict(tmp_path):
    with pytest.raises(c.PolicyFileError, match="no dict"):
        c.load_policy(save_doc(tmp_path / "list.pt", [1, 2, 3]))


def test_parameter_count_is_refused_from_the_integers_alone(tmp_path):
    doc = good_doc()
    doc["architecture"]["hidden"] = [200000, 200000]
    with pytest.raises(c.PolicyFileError, match=r"40,002,000,003 parameters, over the limit"):
        c.load_policy(save_doc(tmp_path / "big.pt", seal(doc)))


def test_a_large_allowed_net_loads_without_initialising(tmp_path):
    torch.manual_seed(0)
    net = c.SchedulerPolicy(hidden=(900, 900))
    assert policyfile.parameter_count(net.sizes) <= policyfile.MAX_PARAMETERS
    c.save_policy(tmp_path / "large.pt", net)
    art = c.load_policy(tmp_path / "large.pt")
    x = torch.randn(8, 5)
    torch.testing.assert_close(art.policy(x), net(x))


def test_digest_mismatch_is_refused(tmp_path, policy_file):
    doc = torch.load(policy_file, weights_only=True)
    doc["state_dict"]["net.2.weight"][3, 4] += 0.0218  # a changed weight, digest left as it was
    with pytest.raises(c.PolicyFileError, match="digest: the contents do not match"):
        c.load_policy(save_doc(tmp_path / "edited.pt", doc))
    doc = torch.load(policy_file, weights_only=True)
    doc["trainer"]["algorithm"] = "someone-else"
    with pytest.raises(c.PolicyFileError, match="digest"):
        c.load_policy(save_doc(tmp_path / "edited.pt", doc))
    doc["digest"] = "0" * 63
    with pytest.raises(c.PolicyFileError, match="digest: must be 64 lower-case hex"):
        c.load_policy(save_doc(tmp_path / "edited.pt", doc))


def test_version_1_without_digest_loads_after_the_crc_check(tmp_path, policy_file):
    doc = torch.load(policy_file, weights_only=True)
    digest = doc.pop("digest")
    doc["version"] = 1
    v1 = save_doc(tmp_path / "v1.pt", doc)
    art = c.load_policy(v1)
    assert art.format_version == 1 and art.digest == content_digest(doc) != digest
    doc["digest"] = digest
    with pytest.raises(c.PolicyFileError, match=r"unknown field.*'digest' in a version-1"):
        c.load_policy(save_doc(tmp_path / "v1d.pt", doc))
    flipped = flip_bytes(v1, tmp_path / "v1-flipped.pt")
    with pytest.raises(c.PolicyFileError, match="damaged: the CRC"):
        c.load_policy(flipped)
    art.save(tmp_path / "upgraded.pt")
    again = c.load_policy(tmp_path / "upgraded.pt")
    assert again.format_version == 2 and again.digest == art.digest
    assert again.trainer == c.load_policy(v1).trainer


@pytest.mark.parametrize("model", ["cem.pt", "dqn.pt", "csnn.pt"])
def test_shipped_models_never_load_changed_after_bit_flips(tmp_path, model):
    """Issue 17: a flipped bit is refused, or it fell in zip padding and the contents are intact."""
    original = artifact.load_policy_file(MODELS / model)
    assert original.format_version == 2 and len(original.digest) == 64
    data = (MODELS / model).read_bytes()
    rng = np.random.default_rng(17)
    refused = 0
    for i, pos in enumerate(rng.integers(0, len(data), 200)):
        flipped = bytearray(data)
        flipped[pos] ^= 1 << int(rng.integers(0, 8))
        path = tmp_path / f"flip{i}.pt"
        path.write_bytes(bytes(flipped))
        try:
            loaded = artifact.load_policy_file(path)
        except c.PolicyFileError as exc:
            assert str(exc).startswith(f"{path}: ")
            refused += 1
            continue
        assert loaded.digest == original.digest, f"bit flip at byte {pos} loaded changed contents"
    assert refused >= 150  # the rest hit alignment padding, which no CRC covers


def test_compressed_or_oversized_files_are_refused(tmp_path, policy_file, monkeypatch):
    deflated = tmp_path / "deflated.pt"
    with zipfile.ZipFile(policy_file) as src, zipfile.ZipFile(deflated, "w") as dst:
        for entry in src.infolist():
            dst.writestr(entry.filename, src.read(entry), zipfile.ZIP_DEFLATED)
    with pytest.raises(c.PolicyFileError, match="compressed or encrypted"):
        c.load_policy(deflated)
    huge = tmp_path / "huge.pt"
    with huge.open("wb") as fh:
        fh.truncate(policyfile.MAX_FILE_BYTES + 1)  # sparse: no disk used
    with pytest.raises(c.PolicyFileError, match="over the 16777216 byte limit"):
        c.load_policy(huge)


def test_fifo_and_directory_are_refused_without_blocking(tmp_path):
    fifo = tmp_path / "policy.pt"
    os.mkfifo(fifo)
    errors = []
    worker = threading.Thread(target=lambda: errors.append(_error_of(fifo)), daemon=True)
    worker.start()
    worker.join(timeout=10)
    assert not worker.is_alive() and "not a regular file" in errors[0]
    assert "is a directory" in _error_of(tmp_path)


def _error_of(path):
    try:
        c.load_policy(path)
    except c.PolicyFileError as exc:
        return str(exc)
    return "loaded"


def test_save_refuses_what_would_not_load(tmp_path):
    nan_net = c.SchedulerPolicy()
    with torch.no_grad():
        nan_net.net[0].weight.fill_(float("nan"))
    with pytest.raises(c.ConfigError, match=r"nan.pt: not saved: state_dict.*NaN"):
        c.save_policy(tmp_path / "nan.pt", nan_net)
    with pytest.raises(c.ConfigError, match=r"not saved|cannot save"):
        c.save_policy(tmp_path / "t.pt", c.SchedulerPolicy(), trainer={"w": torch.zeros(3)})
    assert list(tmp_path.iterdir()) == []


def test_save_writes_plain_unshared_metadata(tmp_path):
    shared = [1, 2, 3]
    trainer = {"a": shared, "b": shared, "score": np.float64(0.5), "n": np.int64(3), "t": (1, 2)}
    c.save_policy(tmp_path / "p.pt", c.SchedulerPolicy(), trainer=trainer)
    back = c.load_policy(tmp_path / "p.pt").trainer
    assert back == {"a": [1, 2, 3], "b": [1, 2, 3], "score": 0.5, "n": 3, "t": [1, 2]}
    assert type(back["score"]) is float and back["a"] is not back["b"]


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


def test_digest_covers_weights_and_metadata():
    doc = good_doc()
    base = content_digest(doc)
    assert content_digest(good_doc()) == base
    changed = good_doc()
    changed["state_dict"]["net.4.bias"][0] = 1e-7
    assert content_digest(changed) != base
    changed = good_doc()
    changed["trainer"]["algorithm"] = "x"
    assert content_digest(changed) != base
    assert content_digest({**doc, "digest": "ignored"}) == base


def _csnn_nets(hidden=16):
    torch.manual_seed(2)
    return [CostToGoNet(hidden) for _ in range(3)]


def test_csnn_round_trip_and_dispatch(tmp_path):
    nets = _csnn_nets()
    sched = save_csnn(tmp_path / "csnn.pt", nets, trainer={"algorithm": "csnn"})
    assert sched.format_version == 2 and len(sched.digest) == 64
    back = artifact.load_policy_file(tmp_path / "csnn.pt")
    assert isinstance(back, c.CSNNScheduler) and back.digest == sched.digest
    states = c.benchmark_ics(30)
    np.testing.assert_array_equal(back(states), c.CSNNScheduler(nets)(states))
    with pytest.raises(c.PolicyFileError, match=r"not a csched policy.*'csched-csnn'"):
        c.load_policy(tmp_path / "csnn.pt")
    assert isinstance(artifact.load_policy_file(c.save_policy(tmp_path / "p.pt", c.SchedulerPolicy()).path), c.PolicyArtifact)  # fmt: skip


@pytest.mark.parametrize(
    ("mutate", "match"),
    [
        (lambda d: d["architecture"].update(hidden=200000), "architecture.hidden: .*parameters"),
        (lambda d: d["architecture"].update(hidden=float("nan")), "must be an integer"),
        (lambda d: d["architecture"].update(skip=False), "architecture.skip"),
        (lambda d: d.update(nets=d["nets"][:2]), "nets: needs one cost-to-go net per controller"),
        (lambda d: d["nets"][1]["scale"].fill_(0.0), r"nets\[1\]\['scale'\]: must be > 0"),
        (lambda d: d["nets"][2].update(skip_weight=torch.zeros(1)), r"nets\[2\]: .*unexpected"),
        (
            lambda d: d["nets"][0].update({"body.0.weight": torch.zeros(16, 4, dtype=torch.bool)}),
            "bool",
        ),
        (lambda d: d["plant"].update(episode_steps=10**12), "plant.episode_steps"),
        (lambda d: d["trainer"].update(x=laughs()), "trainer"),
    ],
)
def test_csnn_defects_are_named(tmp_path, mutate, match):
    doc = csnn_to_dict(_csnn_nets())
    mutate(doc)
    with pytest.raises(c.PolicyFileError, match=match):
        load_csnn(save_doc(tmp_path / "bad.pt", seal(doc)))


def test_csnn_version_1_file_loads(tmp_path):
    doc = csnn_to_dict(_csnn_nets())
    del doc["digest"], doc["csched_version"]
    doc["version"] = 1
    sched = load_csnn(save_doc(tmp_path / "v1.pt", doc))
    assert sched.format_version == 1 and sched.digest == content_digest(doc)


def test_hysteresis_round_trips_and_is_left_out_at_zero(tmp_path):
    torch.manual_seed(0)
    net = c.SchedulerPolicy(hidden=(8,))
    held = c.save_policy(tmp_path / "held.pt", net, hysteresis=0.25)
    assert c.load_policy(tmp_path / "held.pt").hysteresis == 0.25
    assert c.load_policy(tmp_path / "held.pt").scheduler().hysteresis == 0.25
    plain = c.save_policy(tmp_path / "plain.pt", net)
    assert "hysteresis" not in plain.to_dict() and held.to_dict()["hysteresis"] == 0.25
    assert c.load_policy(tmp_path / "plain.pt").hysteresis == 0.0
    assert held.digest != plain.digest  # the margin is part of what the digest covers


def test_a_force_policy_carries_no_hysteresis(tmp_path):
    net = c.SchedulerPolicy(n_out=1)
    with pytest.raises(c.ConfigError, match="hysteresis must be 0 for a 'force' policy"):
        c.save_policy(tmp_path / "f.pt", net, "force", hysteresis=0.5)
    assert not (tmp_path / "f.pt").exists()


def test_a_plain_torch_dict_is_named_as_such(tmp_path):
    """A state_dict saved with torch.save is refused saying what it is and what was expected."""
    path = tmp_path / "state_dict.pt"
    torch.save(torch.nn.Linear(5, 3).state_dict(), path)
    with pytest.raises(
        c.PolicyFileError,
        match=r"plain torch dict with no 'format' field \(keys 'weight', 'bias'; a state_dict\?\)"
        r", expected format 'csched-policy'",
    ):
        c.load_policy(path)
