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
    out = capsys.readouterr()
    assert stop.value.code == 0, out.err
    assert "usage" in out.out.lower()
    options = [line.split()[0] for line in out.out.splitlines() if line.startswith("  --")]
    assert len(options) == len(set(options)), sorted(o for o in options if options.count(o) > 1)


@pytest.mark.parametrize("headline", ["fixed_goal", "goal25", "goal25_pixels"])
def test_every_headline_answers_help_and_a_bare_call_lists_them(headline, capsys):
    from lerobot_orbit.cli.bench import main

    with pytest.raises(SystemExit) as stop:
        main([headline, "--help"])
    assert stop.value.code == 0 and "--out" in capsys.readouterr().out
    with pytest.raises(SystemExit, match="fixed_goal,goal25,goal25_pixels"):
        main([])
