import subprocess
import sys

from citywalker.cli import build_parser


def test_every_command_has_help_with_example():
    parser = build_parser()
    sub = next(a for a in parser._actions if a.dest == "command")
    for name, p in sub.choices.items():
        assert p.epilog and "example:" in p.epilog, f"`citywalker {name} --help` lacks an example"


def test_module_entry_point():
    out = subprocess.run([sys.executable, "-m", "citywalker", "--version"], capture_output=True, text=True)
    assert out.returncode == 0 and "citywalker" in out.stdout


def test_pick_passes_options_on_under_their_own_or_a_new_name():
    import argparse

    from citywalker.cli.common import pick

    args = argparse.Namespace(host="::", port=8443, log="walk.csv", token=None)
    assert pick(args, "host", "port", log_path="log") == {"host": "::", "port": 8443, "log_path": "walk.csv"}
