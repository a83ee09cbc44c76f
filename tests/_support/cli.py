"""Running the command line in-process, and reading its one-line errors."""

from __future__ import annotations

from monsterpp import cli


def run_cli(capsys, load, *argv):
    """``cli.main(argv, load_model=load)`` -> ``(exit status, stdout, stderr)``."""
    rc = cli.main([str(a) for a in argv], load_model=load)
    out, err = capsys.readouterr()
    return rc, out, err


def one_error(err: str) -> str:
    """The one ``monsterpp: error: ...`` line of ``err`` (asserting there is exactly one, no traceback)."""
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("monsterpp: error: ") and "Traceback" not in err, err
    return lines[0]
