"""Every console script answers --help (argparse expands '%' in help text, so one stray percent
sign in a config comment is enough to crash it)."""

import importlib

import pytest

SCRIPTS = ["train", "collect", "encode", "audit", "ablate", "plan_eval", "axes"]


@pytest.mark.parametrize("name", SCRIPTS)
def test_help_exits_cleanly(name, capsys):
    main = importlib.import_module(f"lerobot_orbit.cli.{name}").main
    with pytest.raises(SystemExit) as stop:
        main(["--help"])
    assert stop.value.code == 0, capsys.readouterr().err
    assert "usage" in capsys.readouterr().out.lower()
