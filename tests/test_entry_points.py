"""The installed commands (``[project.scripts]``) and ``python -m hybrid_vb``: each one loads
and answers ``--help``, none is missing, and the umbrella command runs each by name."""

from importlib.metadata import entry_points

import pytest

from hybrid_vb.__main__ import COMMANDS
from hybrid_vb.__main__ import main as umbrella

SCRIPTS = {e.name: e for e in entry_points(group="console_scripts")
           if e.value.startswith("hybrid_vb.")}


def test_every_command_is_installed_and_listed():
    expected = {f"hybrid-vb-{name}": target for name, (target, _) in COMMANDS.items()}
    expected["hybrid-vb"] = "hybrid_vb.__main__:main"
    assert {name: e.value for name, e in SCRIPTS.items()} == expected


@pytest.mark.parametrize("name", sorted(SCRIPTS))
def test_each_command_answers_help(name, capsys):
    main = SCRIPTS[name].load()
    try:
        rc = main(["--help"])
    except SystemExit as exc:  # argparse's --help
        rc = exc.code
    assert rc == 0
    out = capsys.readouterr().out
    assert "usage: " in out
    for markup in (":class:`", ":func:`", ":mod:`", ":meth:`", "``", "**"):  # reST of the API docs
        assert markup not in out, f"{name} --help shows {markup!r}"


def test_plain_help_text_drops_the_rest_markup():
    from hybrid_vb.cli_text import plain

    doc = ("Runs :class:`~hybrid_vb.stream.OnlineEstimator` and :func:`hybrid_vb.feed.x`\n"
           "with ``--refine on``; see :mod:`hybrid_vb.inputs`::\n\n    code\n")
    assert plain(doc) == ("Runs OnlineEstimator and hybrid_vb.feed.x\nwith --refine on; see "
                          "hybrid_vb.inputs:\n\n    code\n")
    assert plain("the **ground frame**, t * dt, a ** b") == "the ground frame, t * dt, a ** b"
    assert plain(None) == ""


def test_the_umbrella_command(capsys, tmp_path):
    assert umbrella([]) == 0
    text = capsys.readouterr().out
    assert all(f"  {name} " in text for name in COMMANDS)
    assert umbrella(["--version"]) == 0
    assert capsys.readouterr().out.startswith("hybrid_vb 0.1.0")
    assert umbrella(["nope"]) == 2
    assert "unknown command 'nope'" in capsys.readouterr().err
    # a command by name gets the remaining arguments: score's own error for a missing folder
    assert umbrella(["score", str(tmp_path / "absent"), str(tmp_path)]) == 2
    assert capsys.readouterr().err.strip().endswith("absent: no such file or folder")


@pytest.mark.parametrize("name", sorted(SCRIPTS))
def test_each_command_refuses_a_bad_option_in_one_line(name, capsys):
    """argparse's own errors (an unknown option, or first a missing argument or a bad
    sub-command) are one ``error:`` line naming the command's --help, as the commands' own
    errors, not a usage block."""
    main = SCRIPTS[name].load()
    try:
        rc = main(["--no-such-option"] if name == "hybrid-vb" else ["--no-such-option", "x"])
    except SystemExit as exc:
        rc = exc.code
    assert rc == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("error: "), err
    assert "usage:" not in err
    if name != "hybrid-vb":  # the umbrella has its own message for an unknown command
        assert err.endswith(" --help)\n") and "python -m hybrid_vb." in err, err


@pytest.mark.parametrize("argv, said", [
    (["build", "--scene", "nope"], "error: argument --scene: invalid choice: 'nope' "),
    (["build"], "error: the following arguments are required: "),
])
def test_a_sub_commands_usage_error_names_the_sub_command(argv, said, capsys):
    from hybrid_vb.data.cli import main

    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert err.startswith(said) and err.endswith("(python -m hybrid_vb.data build --help)\n"), err
    assert err.count("\n") == 1
