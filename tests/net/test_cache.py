"""Network cache helpers (linemark/net/cache.py, preprocess.py): labels at the network size (hidden paint: tests/data/test_visibility.py)."""

from __future__ import annotations

import numpy as np
import pytest

from linemark.net.cache import network_labels
from linemark.net.preprocess import resize_for_network


def test_network_labels_keep_thin_lines_by_area_cover():
    m = np.zeros((50, 40), np.uint8)
    m[:, 10:12] = 1         # 2 px at full size: 0.8 px after a 2.5x shrink, covers >= 30 % of a column
    m[20:22, :] = 3
    lab = network_labels(m, (20, 16))
    assert lab.shape == (20, 16)
    assert (lab[:, 4] == 1).sum() >= 15 and set(np.unique(lab)) <= {0, 1, 3}
    assert (lab[8] == 3).sum() >= 14
    assert network_labels(m, (50, 40)) is m


def test_resize_for_network_shrinks_by_area():
    bev = np.zeros((600, 480, 3), np.uint8)
    bev[:, ::5] = 250                     # 1 px stripes every 5 px average to 50
    out = resize_for_network(bev, (240, 192))
    assert out.shape == (240, 192, 3) and abs(float(out.mean()) - 50) < 2


def test_data_plan_regenerates_sequences_of_another_generator_or_size(tmp_path):
    import json

    from linemark.data.synth import GENERATOR_VERSION
    from linemark.net.data_plan import _complete

    p = tmp_path / "sequence.json"
    meta = {"num_frames": 30, "complete": True, "image_size": [640, 480], "meta": {"generator_version": GENERATOR_VERSION}}
    p.write_text(json.dumps(meta))
    assert _complete(p, 30, (640, 480))
    assert not _complete(p, 30, (256, 192)) and not _complete(p, 40, (640, 480))
    p.write_text(json.dumps({**meta, "meta": {"generator_version": 1}}))      # other images (no contact_uv)
    assert not _complete(p, 30, (640, 480))
    p.write_text(json.dumps({**meta, "meta": {"generator_version": 2}}))      # same images, older line labels
    assert _complete(p, 30, (640, 480))
    p.write_text(json.dumps({**meta, "meta": {"generator_version": GENERATOR_VERSION + 1}}))
    assert not _complete(p, 30, (640, 480))
    p.write_text("{broken")
    assert not _complete(p, 30, (640, 480))


def test_a_root_of_another_render_size_is_refused_not_regenerated(tmp_path):
    import json

    from linemark.data.synth import GENERATOR_VERSION
    from linemark.errors import SequenceError
    from linemark.net.data_plan import SeqSpec, ensure_sequences

    d = tmp_path / "seq" / "default_900000"
    d.mkdir(parents=True)
    meta = {"num_frames": 3, "complete": True, "image_size": [640, 480], "meta": {"generator_version": GENERATOR_VERSION}}
    (d / "sequence.json").write_text(json.dumps(meta))
    before = (d / "sequence.json").read_bytes()
    spec = SeqSpec("default_900000", "default", 900000, 3)
    with pytest.raises(SequenceError, match=r"sequence.json: field 'image_size' is 640x480, but 1280x960 views"):
        ensure_sequences([spec], tmp_path / "seq", image_size=(1280, 960), progress=False)
    assert (d / "sequence.json").read_bytes() == before and sorted(p.name for p in d.iterdir()) == ["sequence.json"]
    # at its own size it is complete: kept as it is
    assert ensure_sequences([spec], tmp_path / "seq", image_size=(640, 480), progress=False) == [d]
    assert (d / "sequence.json").read_bytes() == before


def test_caches_of_two_input_sizes_live_side_by_side(tmp_path):
    """A cache per network input size (sized_cache_root): building one size leaves the other's as it was."""
    from linemark.data.synth import generate_sequence
    from linemark.net.cache import build_cache, sized_cache_root

    seq = tmp_path / "seq"
    generate_sequence(seq, frames=2, seed=5, image_size=(128, 96), progress=False)
    sizes = (((128, 96), (60, 48)), ((256, 192), (60, 48)))
    roots = [sized_cache_root(tmp_path / "cache", f, b) / "seq" for f, b in sizes]
    assert roots[0] != roots[1] and roots[0].parent.name == "views128x96-bev60x48"
    built = [build_cache(seq, r, f, b, progress=False) for r, (f, b) in zip(roots, sizes, strict=True)]
    assert [c.fisheye.shape[-3:-1] for c in built] == [(96, 128), (192, 256)]
    stamp = (roots[0] / "cache.json").stat().st_mtime_ns
    again = build_cache(seq, roots[0], *sizes[0], progress=False)          # already there: not rebuilt
    assert (roots[0] / "cache.json").stat().st_mtime_ns == stamp and len(again) == 2
