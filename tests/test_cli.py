import subprocess
import sys

from citywalker.cli import build_parser


def test_every_command_has_help_with_example():
    parser = build_parser()
    sub = next(a for a in parser._actions if a.dest == "command")
    for name, p in sub.choices.items():
        assert p.epilog and "example:" in p.epilog, f"`citywalker {name} --help` lacks an example"


def test_every_help_page_formats():
    """`citywalker --help` and every sub-command's, nested ones included (a stray "%" once broke the first)."""

    def pages(parser):
        yield parser
        for action in parser._actions:
            if isinstance(action.choices, dict):
                for child in action.choices.values():
                    yield from pages(child)

    for page in pages(build_parser()):
        assert page.format_help().startswith("usage:")
    assert "(95 % CIs)" in build_parser().format_help()


def test_module_entry_point():
    out = subprocess.run([sys.executable, "-m", "citywalker", "--version"], capture_output=True, text=True)
    assert out.returncode == 0 and "citywalker" in out.stdout


def test_pick_passes_options_on_under_their_own_or_a_new_name():
    import argparse

    from citywalker.cli.common import pick

    args = argparse.Namespace(host="::", port=8443, log="walk.csv", token=None)
    assert pick(args, "host", "port", log_path="log") == {"host": "::", "port": 8443, "log_path": "walk.csv"}


class _RunsShell:
    """A pickle payload: unpickling it would run a shell command."""

    def __reduce__(self):
        import os

        return (os.system, ("touch /tmp/citywalker_cli_pwned",))


def _cli(*args: str, cwd) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "citywalker", *args], capture_output=True, text=True, cwd=cwd)


def test_user_errors_are_one_line_exit_2_no_traceback(tmp_path):
    import pathlib

    import torch

    marker = pathlib.Path("/tmp/citywalker_cli_pwned")
    marker.unlink(missing_ok=True)
    evil = tmp_path / "evil.ckpt"
    torch.save({"state_dict": {"model.predictor.x": torch.zeros(1)}, "hyper_parameters": _RunsShell()}, evil)
    cases = {
        "train": (["train", "missing.yaml"], "missing.yaml"),
        "import-checkpoint": (["import-checkpoint", str(evil), "--out", str(tmp_path / "out.ckpt")], "system"),
        "eval": (["eval", "--data", str(tmp_path / "no-such-dataset")], "no-such-dataset"),
    }
    for command, (argv, named) in cases.items():
        r = _cli(*argv, cwd=tmp_path)
        lines = r.stderr.strip().splitlines()
        assert r.returncode == 2, (command, r.stderr)
        assert len(lines) == 1 and lines[0].startswith(f"citywalker {command}: ") and named in lines[0], r.stderr
        assert "Traceback" not in r.stderr
    assert not marker.exists() and not (tmp_path / "out.ckpt").exists()
    debug = _cli("--debug", "train", "missing.yaml", cwd=tmp_path)
    assert debug.returncode == 2 and "Traceback" in debug.stderr  # the traceback on request
