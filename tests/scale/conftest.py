from __future__ import annotations

import pytest


@pytest.fixture(scope="session")
def ray_cluster():
    """One real local Ray cluster (2 CPUs, no dashboard) for the whole test session (~8 s to start)."""
    ray = pytest.importorskip("ray", reason="Ray not installed (pip install 'linemark[ray]')")
    started = not ray.is_initialized()
    if started:
        ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, logging_level="ERROR")
    yield ray
    if started:
        ray.shutdown()


@pytest.fixture(scope="session")
def synth_seqs(tmp_path_factory):
    """Three small generated sequences (20 frames each, 128x96 images, 240x192 BEV), rendered
    through ``generate_sequences`` on the local pool (so generate-on-an-executor is exercised too)."""
    from linemark.geometry.bev import BevSpec
    from linemark.scale.batch import generate_sequences
    from linemark.scale.executor import LocalExecutor

    root = tmp_path_factory.mktemp("scale_seqs")
    spec = BevSpec().scaled_to(240, 192)
    with LocalExecutor(workers=2) as ex:
        res, summaries = generate_sequences(root / "lots", 3, 11, "default", (128, 96), spec, executor=ex, frames=20,
                                            progress=False)
    assert res.failed == []
    return [str(s.path) for s in summaries]
