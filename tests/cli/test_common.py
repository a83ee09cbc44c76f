"""monsterpp.cli.common: the library's parameter names shown as the running parser's flags."""

import argparse
import os
import subprocess
import sys
from pathlib import Path

from monsterpp.cli import build_parser
from monsterpp.cli.common import flag_message, flag_names


def test_parameter_names_become_the_flags_of_the_running_parser():
    p = argparse.ArgumentParser()
    p.add_argument("--max-disp", "-m", type=int)
    p.add_argument("--no-ply", action="store_true")
    other = argparse.ArgumentParser()
    other.add_argument("--max-disp-range", dest="max_disp")
    assert flag_names(p) == {"help": "--help", "max_disp": "--max-disp", "no_ply": "--no-ply"}
    msg = "`max_disp` must be positive; `no_ply` applies to depth; `init_disp` has no flag"
    assert flag_message(msg, p) == "--max-disp must be positive; --no-ply applies to depth; `init_disp` has no flag"
    assert flag_message("`max_disp`", other, p) == "--max-disp-range"  # the first parser that has it wins


def test_every_subcommand_is_reachable_for_translation():
    names = flag_names(build_parser())
    assert names["focal"] == "--focal" and names["side_by_side"] == "--side-by-side"
    assert names["depth_range"] == "--depth-range" and names["run_dir"] == "--run-dir"


def test_the_whole_parser_builds_without_importing_torch():
    # `monsterpp --help` and every command's argument errors come before torch's import (1-2 s).
    code = ("import sys\nfrom monsterpp.cli import build_parser\nbuild_parser()\n"
            "print(sorted(m for m in sys.modules if m.split('.')[0] == 'torch'))\n")
    src = str(Path(__file__).resolve().parents[2] / "src")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120,
                         env=dict(os.environ, PYTHONPATH=src))
    assert res.returncode == 0, res.stderr[-2000:]
    assert res.stdout.strip().splitlines()[-1] == "[]"
