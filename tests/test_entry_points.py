"""The installed commands (``[project.scripts]``): each one loads and answers ``--help``, and
every module with a command line has one."""

from importlib.metadata import entry_points

import pytest

SCRIPTS = {e.name: e for e in entry_points(group="console_scripts")
           if e.value.startswith("hybrid_vb.")}
MODULES = ("hybrid_vb.smooth", "hybrid_vb.data.cli", "hybrid_vb.train", "hybrid_vb.evaluate",
           "hybrid_vb.bench", "hybrid_vb.export", "hybrid_vb.score", "hybrid_vb.calibration.cli")


def test_every_command_line_module_is_installed_as_a_command():
    assert sorted(e.value for e in SCRIPTS.values()) == sorted(f"{m}:main" for m in MODULES)
    assert all(name.startswith("hybrid-vb-") for name in SCRIPTS)


@pytest.mark.parametrize("name", sorted(SCRIPTS))
def test_each_command_answers_help(name, capsys):
    main = SCRIPTS[name].load()
    with pytest.raises(SystemExit) as exc:
        main(["--help"])
    assert exc.value.code == 0
    assert capsys.readouterr().out.startswith("usage: ")
