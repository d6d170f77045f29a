"""The command line: every command is built, and a broken command module is an error, not a skip."""

import pytest

from services import cli


def test_every_command_module_exists_with_its_entry_points():
    import importlib

    for name, (module, _) in cli.COMMANDS.items():
        mod = importlib.import_module(module)
        assert callable(mod.add_arguments) and callable(mod.run), name
    assert set(cli.build_parser()._subparsers._group_actions[0].choices) == set(cli.COMMANDS)


def test_a_missing_command_module_is_an_import_error(monkeypatch):
    monkeypatch.setitem(cli.COMMANDS, "ghost", ("services.no_such_command", "nothing"))
    with pytest.raises(ModuleNotFoundError, match="services.no_such_command"):
        cli.build_parser()


def test_up_refuses_an_unknown_service(capsys):
    assert cli.main(["up", "--only", "nosuch", "--no-gateway"]) == 2
    assert "unknown service(s) nosuch" in capsys.readouterr().err


def test_no_command_writes_into_the_package_by_default():
    # run outputs belong to docs/, data/ or the state directory, never next to the code
    parser = cli.build_parser()
    for name, sub in parser._subparsers._group_actions[0].choices.items():
        for action in sub._actions:
            default = action.default
            if isinstance(default, str):
                assert not default.lstrip("./").startswith(("services/", "proto/")), (name, action.dest, default)
