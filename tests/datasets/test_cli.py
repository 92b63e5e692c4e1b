"""The command line: bad input is one line on stderr, exit code 2, no traceback."""

import subprocess
import sys

import pytest

BAD_INPUTS = [
    ["terrain", "preview", "--seed", "-1", "--out", "{tmp}/p.png"],
    ["render", "frame", "--seed", "x", "--altitude", "500", "--out", "{tmp}/r"],
    ["dataset", "build", "no-such-recipe", "--out", "{tmp}/d"],
    ["dataset", "build", "small", "--recycle", "0", "--out", "{tmp}/d"],
    ["dataset", "build", "small", "--shard-size", "0", "--out", "{tmp}/d"],
    ["train", "{tmp}/missing", "--out", "{tmp}/m.json"],
    ["evaluate", "{tmp}", "--model", "{tmp}/missing.json", "--out", "{tmp}/res"],
    ["report", "{tmp}/missing"],
    ["bench", "--only", "nothing", "--out", "{tmp}/b.json"],
    ["no-such-command"],
]


def _run(args):
    return subprocess.run(
        [sys.executable, "-m", "landsafe.datasets.cli", *args],
        capture_output=True, text=True, timeout=120,
    )


@pytest.mark.parametrize("argv", BAD_INPUTS, ids=lambda a: " ".join(a[:2]))
def test_bad_input_is_one_line_and_exit_2(argv, tmp_path):
    res = _run([a.format(tmp=tmp_path) for a in argv])
    assert res.returncode == 2, res.stderr
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, res.stderr
    assert lines[0].startswith("landsafe: error:")
    assert "Traceback" not in res.stderr
    assert not (tmp_path / "d").exists()  # nothing rendered before the error


def test_help_everywhere():
    for argv in (["--help"], ["terrain", "--help"], ["render", "frame", "--help"],
                 ["dataset", "build", "--help"], ["train", "--help"], ["bench", "--help"]):
        res = _run(argv)
        assert res.returncode == 0 and "usage:" in res.stdout, argv
