"""A quadctl command that has done its work ignores SIGINT and SIGTERM: a stop request
arriving while Python shuts down (when its handlers are the defaults again) cannot kill it
with −2 instead of letting it end."""

from __future__ import annotations

import signal

from quadctl.cli.main import main


def test_a_finished_command_ignores_stop_signals(capsys):
    before = {sig: signal.getsignal(sig) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        assert main(["schema", "setpoint"]) == 0
        assert '"title"' in capsys.readouterr().out
        assert signal.getsignal(signal.SIGINT) == signal.SIG_IGN
        assert signal.getsignal(signal.SIGTERM) == signal.SIG_IGN
    finally:
        for sig, handler in before.items():
            signal.signal(sig, handler)
