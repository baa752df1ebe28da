"""Fingerprints of the library's own source: which code made a cached artefact.

A cached artefact (a rendered sequence, an exported graph) is stale when the code that made it changed. Hashing
a fixed folder both misses and over-reaches: ``linemark/data/*.py`` misses the fisheye camera model, which
renders every image but lives in ``linemark/geometry``, and takes in the sequence reader and the writer's
folder checks, whose edits change no byte of a sequence. So a fingerprint here covers exactly the modules of
this package that a few *root* modules reach by their imports (:func:`module_closure`): every ``import
linemark.x`` and ``from linemark.x import y`` anywhere in a module (at its top or inside a function), with
the packages above each module (their ``__init__`` runs on import), followed to a fixed point. The closure is
static: code reached only through ``importlib`` or a string is not in it.

Only this package's files count. Third-party code (NumPy, OpenCV) is not hashed; a library upgrade that
changes outputs is the caller's to record (the sequences' metadata keeps the generator's version).
"""

from __future__ import annotations

import ast
import functools
import hashlib
from collections.abc import Iterable
from pathlib import Path

PACKAGE = "linemark"
_PACKAGE_DIR = Path(__file__).resolve().parent


def _module_file(name: str, package_dir: Path, package: str) -> Path | None:
    """The source file of module ``name`` (dotted, under ``package``) in ``package_dir``, None if it has none."""
    parts = name.split(".")
    if parts[0] != package:
        return None
    base = package_dir.joinpath(*parts[1:])
    for f in (base.with_suffix(".py") if len(parts) > 1 else None, base / "__init__.py"):
        if f is not None and f.is_file():
            return f
    return None


def _imported_names(tree: ast.AST, module: str, is_package: bool) -> set[str]:
    """Dotted names of the modules an AST imports, or may import (``from a import b``: ``a`` and ``a.b``)."""
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:            # relative: resolved against this module's package
                pkg = module.split(".") if is_package else module.split(".")[:-1]
                pkg = pkg[: len(pkg) - (node.level - 1)]
                base = ".".join(pkg + ([node.module] if node.module else []))
            else:
                base = node.module or ""
            names.add(base)
            names.update(f"{base}.{a.name}" for a in node.names)
    return names


def module_closure(roots: Iterable[str], package_dir: Path | None = None, package: str = PACKAGE) -> list[Path]:
    """The source files (sorted) of the modules ``roots`` (dotted names under ``package``) and of every module of
    ``package`` they reach by imports, with the packages above each (see the module doc). ``package_dir``: the
    package's folder (default: this one). A root without a source file is a ``ValueError``."""
    pdir = Path(package_dir) if package_dir is not None else _PACKAGE_DIR
    todo = list(roots)
    for r in todo:
        if _module_file(r, pdir, package) is None:
            raise ValueError(f"module_closure: root module '{r}' has no source file under {pdir}")
    seen: dict[str, Path] = {}
    while todo:
        name = todo.pop()
        if name in seen:
            continue
        f = _module_file(name, pdir, package)
        if f is None:             # a name imported from a module (a function, a class), not a module
            continue
        seen[name] = f
        parts = name.split(".")
        todo.extend(".".join(parts[:i]) for i in range(1, len(parts)))      # the packages above it
        tree = ast.parse(f.read_bytes(), filename=str(f))
        todo.extend(n for n in _imported_names(tree, name, f.name == "__init__.py")
                    if n.split(".")[0] == package and n not in seen)
    return sorted(set(seen.values()))


def source_hash(roots: Iterable[str], extra: bytes = b"", package_dir: Path | None = None, package: str = PACKAGE,
                length: int = 12) -> str:
    """Short SHA-1 (``length`` hex digits) of the :func:`module_closure` of ``roots``: each file's path relative
    to the package's parent and its bytes, in sorted order, then ``extra`` (e.g. a config). Moving, adding to
    or editing any module in the closure changes it; editing a module outside it does not. Memoised on the
    package's files' sizes and modification times (parsing the closure takes about 0.1 s; their stat a few ms)."""
    pdir = Path(package_dir) if package_dir is not None else _PACKAGE_DIR
    stamp = tuple((str(f), st.st_mtime_ns, st.st_size) for f in sorted(pdir.rglob("*.py")) for st in (f.stat(),))
    return _source_hash(tuple(roots), bytes(extra), str(pdir), package, length, stamp)


@functools.lru_cache(maxsize=16)
def _source_hash(roots: tuple[str, ...], extra: bytes, pdir: str, package: str, length: int, stamp: tuple) -> str:
    h = hashlib.sha1()
    for f in module_closure(roots, Path(pdir), package):
        h.update(f.relative_to(Path(pdir).parent).as_posix().encode() + b"\0")
        h.update(f.read_bytes())
    h.update(extra)
    return h.hexdigest()[:length]
