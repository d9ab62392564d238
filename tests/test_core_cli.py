"""`csched.cli.run_cli`, the one exit path of every command: an error is one line and exit 2,
Ctrl-C 130, SIGTERM 143 with every `finally` run, also when a C extension turned the signal's
exception into one of its own; anything else is a bug and propagates."""

from __future__ import annotations

import os
import signal
import time

import pytest

import csched as c
from csched.cli import run_cli
from csched.shutdown import Terminated, keeping_termination_handlers, signal_of


def _signal_then(signum: int, rewrap: bool):
    """A command's main that receives `signum`; with `rewrap`, as pybind11 does during an
    import, the signal's exception comes out as an ImportError."""
    ran_finally: list[bool] = []

    def main(argv) -> int:
        try:
            try:
                os.kill(os.getpid(), signum)
                time.sleep(5)  # the handler raises here at once
            except BaseException as exc:
                if rewrap:
                    raise ImportError("initialization failed") from exc
                raise
        finally:
            ran_finally.append(True)
        return 0

    return main, ran_finally


@pytest.mark.parametrize(("signum", "status", "line"), [
    (signal.SIGINT, 130, "prog: interrupted"),
    (signal.SIGTERM, 143, "prog: terminated"),
])  # fmt: skip
@pytest.mark.parametrize("rewrap", [False, True])
def test_a_signal_ends_the_command_with_its_status_and_one_line(capsys, signum, status, line,
                                                                rewrap):  # fmt: skip
    main, ran_finally = _signal_then(signum, rewrap)
    assert run_cli("prog", main, []) == status
    assert capsys.readouterr().err.strip() == line
    assert ran_finally == [True]
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler  # handlers restored


def test_an_error_is_one_line_and_exit_2_and_a_bug_propagates(capsys):
    def refuses(argv) -> int:
        raise c.ConfigError("--n must be >= 1")

    assert run_cli("prog", refuses, []) == 2
    assert capsys.readouterr().err == "prog: error: --n must be >= 1\n"

    def crashes(argv) -> int:
        raise ImportError("a real missing module")

    with pytest.raises(ImportError, match="a real missing module"):
        run_cli("prog", crashes, [])


def test_signal_of_follows_the_chain_a_c_extension_leaves():
    def chained(inner: BaseException) -> BaseException:
        try:
            try:
                raise inner
            except BaseException as exc:
                raise SystemError("returned a result with an exception set") from exc
        except SystemError as outer:
            return outer

    assert signal_of(KeyboardInterrupt()) == signal.SIGINT
    assert signal_of(Terminated(signal.SIGHUP)) == signal.SIGHUP
    assert signal_of(chained(Terminated(signal.SIGTERM))) == signal.SIGTERM  # Ray's wait
    assert signal_of(chained(ValueError("a real error"))) is None
    assert signal_of(ValueError("no signal")) is None


def test_termination_handlers_survive_a_library_that_installs_its_own():
    def ours(signum, frame) -> None: ...

    previous = signal.signal(signal.SIGTERM, ours)
    try:
        with keeping_termination_handlers():
            signal.signal(signal.SIGTERM, signal.SIG_DFL)  # what ray.init does, natively
        assert signal.getsignal(signal.SIGTERM) is ours
    finally:
        signal.signal(signal.SIGTERM, previous)
