"""linemark.source_hash: which modules a fingerprint covers, and that an edit outside them leaves it alone."""

from pathlib import Path

import pytest

from linemark.data.synth import GENERATOR_ROOTS, generator_code_hash
from linemark.source_hash import module_closure, source_hash

PKG = Path(__file__).resolve().parents[1] / "linemark"


def _toy_package(root: Path) -> Path:
    """toy/: a imports b at the top and c inside a function (relatively); d is imported by nobody;
    sub/e imports a name from a (not a module); sub/__init__ imports nothing."""
    pkg = root / "toy"
    (pkg / "sub").mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "a.py").write_text("import os\nfrom toy.b import thing\n\ndef f():\n    from . import c\n    return c\n")
    (pkg / "b.py").write_text("thing = 1\n")
    (pkg / "c.py").write_text("import numpy\n")
    (pkg / "d.py").write_text("import toy.a\n")
    (pkg / "sub" / "__init__.py").write_text("")
    (pkg / "sub" / "e.py").write_text("from toy.a import f\n")
    return pkg


def test_closure_follows_top_level_function_level_and_relative_imports(tmp_path):
    pkg = _toy_package(tmp_path)
    names = [p.relative_to(tmp_path).as_posix() for p in module_closure(["toy.a"], pkg, "toy")]
    assert names == ["toy/__init__.py", "toy/a.py", "toy/b.py", "toy/c.py"]
    # a submodule brings the packages above it; a name imported from a module is not a module
    names = [p.relative_to(tmp_path).as_posix() for p in module_closure(["toy.sub.e"], pkg, "toy")]
    assert names == ["toy/__init__.py", "toy/a.py", "toy/b.py", "toy/c.py", "toy/sub/__init__.py", "toy/sub/e.py"]


def test_hash_changes_only_with_the_closure(tmp_path):
    pkg = _toy_package(tmp_path)
    h0 = source_hash(["toy.a"], package_dir=pkg, package="toy")
    (pkg / "d.py").write_text("import toy.a\nx = 2\n")                 # outside the closure
    assert source_hash(["toy.a"], package_dir=pkg, package="toy") == h0
    (pkg / "c.py").write_text("import numpy\ny = 3\n")                 # reached only through a function's import
    h1 = source_hash(["toy.a"], package_dir=pkg, package="toy")
    assert h1 != h0
    assert source_hash(["toy.a"], extra=b"cfg", package_dir=pkg, package="toy") != h1
    (pkg / "b.py").write_text("import toy.d\nthing = 1\n")             # a new import pulls d in
    assert pkg / "d.py" in module_closure(["toy.a"], pkg, "toy")


def test_unknown_root_is_refused(tmp_path):
    pkg = _toy_package(tmp_path)
    with pytest.raises(ValueError, match="toy.nope"):
        module_closure(["toy.nope"], pkg, "toy")


def test_generator_hash_covers_the_renderer_not_the_reader():
    files = {p.relative_to(PKG).as_posix() for p in module_closure(GENERATOR_ROOTS)}
    # what decides a frame's bytes, wherever it lives
    for f in ("data/scene.py", "data/render.py", "data/frame_io.py", "data/ground_truth.py", "geometry/camera.py",
              "geometry/synthetic_rig.py", "geometry/bev.py"):
        assert f in files, f
    # what does not: the reader, the writer's folder checks, orchestration, the pipeline
    for f in ("data/sequence.py", "data/sequence_writer.py", "data/synth.py", "data/demo.py", "pipeline.py",
              "scale/plan.py"):
        assert f not in files, f
    assert generator_code_hash() == source_hash(GENERATOR_ROOTS)
