"""Generic behaviour of the ``lbdem`` command line (every subcommand).

- ``lbdem --help`` lists every subcommand module that exists;
- every subcommand's ``--help`` works, and every option taking a number states its
  unit (or says it is dimensionless / a count);
- commands that read a stack take the shared stack options;
- a user error is one line on stderr, exit status 2, no traceback; ``--debug`` shows it.
"""

from __future__ import annotations

import argparse
import re
import subprocess
import sys

import pytest

from lbdem import cli

# words that state a unit or say that a number has none
UNIT = re.compile(
    r"(?<![A-Za-z'’])(m|mm|um|µm|nm|s|ms|kg|g|Pa|N|K|Hz|J|W|rad|deg|degrees?|m\^[23]|m/s|m/s\^2|"
    r"kg/m\^3|Pa s|m\^2/s|1/s|voxels?|lu|lattice units?|steps?|dimensionless|counts?|number|"
    r"fraction|ratio|percent|%|seed|threads?|cores?|bytes?|MiB|GiB|grains?|particles?|"
    r"samples?|iterations?|frames?|per)(?![A-Za-z])|\(1\)")  # "(1)": SI notation for dimensionless

STACK_OPTIONS = {"--voxel-size", "--shape", "--dtype", "--byte-order", "--dataset"}


def _run(*argv):
    return subprocess.run([sys.executable, "-m", "lbdem", *argv], capture_output=True, text=True,
                          timeout=120)


def _subparsers():
    parser = cli.build_parser()
    action = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return parser, action.choices


def test_top_level_help_lists_subcommands():
    r = _run("--help")
    assert r.returncode == 0, r.stderr
    names = list(cli._load_commands())
    assert "info" in names
    for name in names:
        assert re.search(rf"^\s+{name}\s", r.stdout, re.M), f"'{name}' missing from lbdem --help"
    assert "SI units" in r.stdout


def test_every_subcommand_help_works(capsys):
    _, subs = _subparsers()
    for name in subs:
        with pytest.raises(SystemExit) as exc:
            cli.main([name, "--help"])
        assert exc.value.code == 0, name
        out = capsys.readouterr().out
        assert out.startswith(f"usage: lbdem {name}"), name


def test_numeric_options_state_units():
    _, subs = _subparsers()
    missing = []
    for name, sub in subs.items():
        for a in sub._actions:
            if not a.option_strings or a.type not in (int, float) or a.help == argparse.SUPPRESS:
                continue
            if not UNIT.search(a.help or ""):
                missing.append(f"lbdem {name} {a.option_strings[0]}: {a.help!r}")
    assert not missing, "options whose help states no unit:\n" + "\n".join(missing)


def test_stack_reading_commands_share_options():
    _, subs = _subparsers()
    for name, sub in subs.items():
        opts = {o for a in sub._actions for o in a.option_strings}
        # --voxel-size alone may be an output setting (lbdem voxelise); the RAW/dataset
        # options mean the command reads a stack, and then it must take all of them
        if opts & (STACK_OPTIONS - {"--voxel-size"}):
            assert STACK_OPTIONS <= opts, f"lbdem {name} lacks {sorted(STACK_OPTIONS - opts)}"
    assert STACK_OPTIONS <= {o for a in subs["info"]._actions for o in a.option_strings}


def test_user_error_is_one_line_without_traceback(tmp_path):
    r = _run("info", str(tmp_path / "missing.tif"))
    assert r.returncode == 2
    assert "Traceback" not in r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    assert lines[0] == f"lbdem info: error: {tmp_path / 'missing.tif'}: no such file or folder"
    assert r.stdout == ""


def test_debug_shows_traceback(tmp_path):
    for argv in (["--debug", "info", str(tmp_path / "missing.tif")],
                 ["info", "--debug", str(tmp_path / "missing.tif")]):
        r = _run(*argv)
        assert r.returncode != 0
        assert "Traceback" in r.stderr and "InputError" in r.stderr, argv


def test_no_command_prints_help_and_exits_2(capsys):
    assert cli.main([]) == 2
    assert "usage: lbdem" in capsys.readouterr().out


def test_bad_option_value_exits_2(capsys):
    with pytest.raises(SystemExit) as exc:
        cli.main(["info", "x.raw", "--shape", "1", "2"])
    assert exc.value.code == 2
    assert "--shape" in capsys.readouterr().err
