"""Package-level contracts: the library imports without torch or a UI, the CLI answers --help."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import linemark

PKG = Path(linemark.__file__).resolve().parent


def _imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text())
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(a.name.split(".")[0] for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module.split(".")[0])
    return names


def test_library_never_imports_ui_outside_its_sinks():
    offenders = []
    for py in PKG.rglob("*.py"):
        rel = py.relative_to(PKG)
        if rel.parts[0] == "log":
            continue
        bad = _imports(py) & {"viser", "rerun", "linemark_studio"}
        if bad:
            offenders.append(f"{rel}: {sorted(bad)}")
    assert not offenders, offenders


def test_import_and_cli_help_work_without_torch():
    code = (
        "import sys; sys.modules['torch'] = None\n"
        "import linemark, linemark.cli\n"
        "p = linemark.cli.build_parser()\n"
        "assert p.format_help()\n"
        "print('ok')\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip().endswith("ok")


def test_every_subcommand_has_help():
    from linemark.cli import COMMANDS

    for name in COMMANDS:
        out = subprocess.run([sys.executable, "-m", "linemark.cli", name, "--help"], capture_output=True, text=True,
                             timeout=120)
        assert out.returncode == 0, (name, out.stderr)
        assert "usage: linemark" in out.stdout and len(out.stdout) > 200, (name, out.stdout)


def _repo_files(root: Path) -> list[Path]:
    """Tracked + untracked-not-ignored files (what a commit would hold); all files outside git."""
    try:
        out = subprocess.run(["git", "ls-files", "-co", "--exclude-standard"], cwd=root, capture_output=True,
                             text=True, timeout=60, check=True).stdout
        return [root / line for line in out.splitlines() if line]
    except (OSError, subprocess.SubprocessError):
        return [p for p in root.rglob("*") if ".git" not in p.parts]


def test_no_machine_paths_in_repository():
    root = PKG.parent
    needles = ("/work/", "/root/", "pypi.org", "files.pythonhosted")
    hits = []
    for path in _repo_files(root):
        if path.resolve() == Path(__file__).resolve() or not path.is_file():
            continue
        if path.suffix not in {".py", ".md", ".toml", ".json", ".yaml", ".yml", ".txt", ".cfg", ".sh", ""}:
            continue
        text = path.read_text(errors="ignore")
        hits += [f"{path.relative_to(root)}: {n}" for n in needles if n in text]
    assert not hits, hits
