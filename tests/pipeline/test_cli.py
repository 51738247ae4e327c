import importlib

import pytest

from pipeline.cli import COMMANDS, build_parser, main


@pytest.mark.parametrize("name", sorted(COMMANDS))
def test_every_command_module_has_the_interface(name):
    module = importlib.import_module(f"pipeline.commands.{COMMANDS[name][0]}")
    assert callable(module.add_arguments)
    assert callable(module.run)
    # Its arguments build without touching any other command's module.
    build_parser(name)


def test_help_lists_every_command(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["--help"])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    for name in COMMANDS:
        assert name in out


def test_version(capsys):
    with pytest.raises(SystemExit):
        main(["--version"])
    assert capsys.readouterr().out.startswith("mlo ")


def test_simulate_a_seabed_family(tmp_path, capsys):
    import json

    args = ["--out", str(tmp_path), "--seed", "5", "--legs", "1", "--objects", "2"]
    code = main(["simulate", *args, "--family", "boulder_field"])
    assert code == 0 and "seabed family boulder_field" in capsys.readouterr().out
    truth = json.loads((tmp_path / "truth.json").read_text())
    assert truth["seabed"]["family"] == "boulder_field"
    with pytest.raises(SystemExit):
        main(["simulate", "--out", str(tmp_path / "x"), "--family", "lava"])
    assert "invalid choice: 'lava'" in capsys.readouterr().err
