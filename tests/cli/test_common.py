"""monsterpp.cli.common: the library's parameter names shown as the running parser's flags."""

import argparse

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
