"""The README cannot drift from the code: each of its Python blocks and each ``warp-mppi`` command it
shows runs (runs shortened to a second of simulated time) in a fresh interpreter, and its synopsis
of ``warp-mppi run`` lists every option the command has."""

import os
import re
import shlex
import subprocess
import sys

import pytest
from scripts import ROOT

from warp_mppi import cli

README = (ROOT / "README.md").read_text()
BLOCKS = re.findall(r"^```(\w*)\n(.*?)^```", README, flags=re.M | re.S)


def _commands() -> list[str]:
    """Every ``warp-mppi ...`` command of the README: the ones in its bash blocks (after ``&&`` too)
    and the inline ones (`warp-mppi list`), placeholders (NAME, FILE, [...]) excluded."""
    found = []
    for lang, body in BLOCKS:
        if lang == "bash":
            found += [part.strip() for line in body.splitlines() for part in line.split("&&")]
    found += re.findall(r"`(warp-mppi [^`]+)`", README)
    commands = []
    for c in found:
        words = c.split()
        if words[:1] != ["warp-mppi"] or len(words) < 2 or any(re.search(r"[A-Z]{3,}|[\[\]|]", w) for w in words):
            continue
        if c not in commands:
            commands.append(c)
    return commands


def _run(args, cwd, timeout=300):
    env = {**os.environ, "PYTHONWARNINGS": ""}
    return subprocess.run(args, capture_output=True, text=True, cwd=cwd, timeout=timeout, env=env)


def test_the_readme_shows_code_and_commands():
    assert [lang for lang, _ in BLOCKS if lang == "python"], "no Python block found"
    assert {"warp-mppi run obstacles --record obstacles.rrd", "warp-mppi list"} <= set(_commands())


@pytest.mark.parametrize("index", [i for i, (lang, _) in enumerate(BLOCKS) if lang == "python"])
def test_python_block_runs(index, tmp_path):
    code = BLOCKS[index][1]
    p = _run([sys.executable, "-c", code], tmp_path)
    assert p.returncode == 0, f"README Python block {index} failed:\n{code}\n{p.stderr[-3000:]}"


@pytest.mark.parametrize("command", _commands())
def test_warp_mppi_command_runs(command, tmp_path):
    args = shlex.split(command)
    if args[1] == "run":
        args += ["--duration", "1"]  # a second of simulated time: the command, not the study, is tested
    p = _run([sys.executable, "-m", "warp_mppi.cli", *args[1:]], tmp_path)
    assert p.returncode == 0, f"{command}: exit {p.returncode}\n{p.stderr}"
    assert p.stderr == ""  # nothing of Warp's, no warning, no progress line (not a terminal)
    for flag in ("--record", "--json"):
        if flag in args:
            assert (tmp_path / args[args.index(flag) + 1]).is_file()
    if args[1] == "new-vehicle":
        assert (tmp_path / f"{args[2]}.yaml").is_file()


def test_synopsis_lists_every_option_of_run(capsys):
    synopsis = next(body for lang, body in BLOCKS if lang == "" and "warp-mppi run" in body)
    pattern = r"(?<![\w-])(--[a-z][a-z-]*|-v)\b"
    options = {}
    for sub in ("list", "check-vehicle", "new-vehicle", "run", "bake-grid"):
        assert f"warp-mppi {sub}" in synopsis
        with pytest.raises(SystemExit):
            cli.main([sub, "--help"])
        options[sub] = set(re.findall(pattern, capsys.readouterr().out)) - {"--help"}
    shown = set(re.findall(pattern, synopsis))
    options = {sub: {"-v" if o == "--verbose" else o for o in found} for sub, found in options.items()}  # -v, --verbose
    assert options["run"] and options["run"] <= shown, f"the synopsis lacks {sorted(options['run'] - shown)}"
    every = set().union(*options.values())
    assert shown <= every, f"the synopsis shows options warp-mppi does not have: {sorted(shown - every)}"
