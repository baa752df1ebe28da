"""The contact-shadow profile and check (linemark/eval/contact.py) on a rendered sequence."""

import json

import pytest

from linemark.eval.contact import main, measure, report


@pytest.fixture(scope="module")
def rendered(tmp_path_factory):
    from linemark.data import synth

    return synth.generate_sequence(tmp_path_factory.mktemp("contact") / "s", 3, 950000, image_size=(640, 480),
                                   progress=False)


def test_the_floor_darkens_across_the_true_edge_and_the_refinement_finds_it(rendered):
    r = measure([str(rendered)], every=1, progress=False)
    offs, prof = r["offsets_m"], r["profile"]["all"]["ratio"]
    assert prof[0] == pytest.approx(1.0, abs=0.05)               # the floor, 0.6 m in front of the edge
    assert prof[offs.index(0.3)] < 0.7                           # the shadow under the car
    assert 0.6 < r["suggested_contact_ratio"] < 0.95
    c = r["check"]
    assert c["cars"] > 10 and c["refined"] > 0
    assert c["within_tol_share"] > 0.6                           # from 0.3 m off: never within 0.15 m before
    text = report(r)
    assert "Suggested contact_ratio" in text and "within 0.15 m" in text


def test_cli_writes_json_and_refuses_a_sequence_without_ground_truth(rendered, tmp_path, capsys):
    out = tmp_path / "c.json"
    assert main([str(rendered), "--every", "2", "--no-progress", "--json", str(out)]) == 0
    assert json.loads(out.read_text())["every"] == 2
    from _linemark_toy import write_toy_sequence

    bare = write_toy_sequence(tmp_path / "bare", frames=2, has_gt=False)
    assert main([str(bare), "--no-progress"]) == 2
    assert "has_ground_truth" in capsys.readouterr().err
    assert main([str(rendered), "--every", "0", "--no-progress"]) == 2


def test_a_perception_s_cars_before_and_after(rendered):
    from linemark.pipeline import NoisyGtPerception

    class Noisy(NoisyGtPerception):          # the noisy oracle with a key-point noise model, as the network has
        keypoint_std_m = (0.56, 0.56, 0.30, 0.30)

    r = measure([str(rendered)], every=1, progress=False, perception=Noisy(0))
    p = r["perception"]
    assert p["cars"] > 0 and p["refined"] > 0
    assert 0.0 <= p["within_tol_share_before"] <= 1.0 and 0.0 <= p["within_tol_share_after"] <= 1.0
    # (the noisy oracle's key points here: 40 % within 0.15 m, rms 0.31 m; refined: 53 %, 0.20 m)
    assert p["within_tol_share_after"] > p["within_tol_share_before"]
    assert p["rms_m_after"] < p["rms_m_before"]
    assert "Perception" in report(r)
    # the cars in angled rows (this sequence has some): before, uncorrected and corrected, and the suggestion
    g = p["angled"]
    assert 0 < g["refined"] <= p["refined"]
    assert g["suggested_contact_angled_outward_m"] == pytest.approx(-g["median_error_m_uncorrected"])
    assert "in angled rows" in report(r) and "suggested contact_angled_outward_m" in report(r)
    # the noisy oracle has no key-point refiner: none of its cars is the refiner's
    assert r["refiner_cars"]["cars"] == 0 and "key-point refiner" not in report(r)
    # without a noise model nothing is refined, and the report says so
    r = measure([str(rendered)], every=1, progress=False, perception=NoisyGtPerception(0))
    assert r["perception"]["refined"] == 0 and "none of its" in report(r)


def test_the_angled_shift_is_written_to_a_sidecar_only_when_measured_enough(rendered, tmp_path, capsys):
    import copy
    import shutil

    from linemark.errors import LineMarkError
    from linemark.eval.contact import MIN_ANGLED_CARS, write_angled_shift
    from linemark.net.runtime import MODELS_DIR, LineMarkRuntime
    from linemark.pipeline import NoisyGtPerception

    for ext in (".onnx", ".json"):
        shutil.copy(MODELS_DIR / f"small{ext}", tmp_path / f"small{ext}")
    onnx, side = tmp_path / "small.onnx", tmp_path / "small.json"

    class Noisy(NoisyGtPerception):
        keypoint_std_m = (0.56, 0.56, 0.30, 0.30)

    r = measure([str(rendered)], every=1, progress=False, perception=Noisy(0))
    assert 0 < r["perception"]["angled"]["refined"] < MIN_ANGLED_CARS     # three frames: too few to calibrate with
    before = side.read_text()
    with pytest.raises(LineMarkError, match="fewer than"):
        write_angled_shift(onnx, r, 1)
    assert side.read_text() == before
    many = copy.deepcopy(r)
    many["perception"]["angled"].update(refined=MIN_ANGLED_CARS, suggested_contact_angled_outward_m=-0.05)
    with pytest.raises(LineMarkError, match="outside"):          # (the noisy oracle's land outward, not inward)
        write_angled_shift(onnx, many, 1)
    assert side.read_text() == before
    many["perception"]["angled"]["suggested_contact_angled_outward_m"] = 0.17123
    write_angled_shift(onnx, many, 1)
    d = json.loads(side.read_text())
    assert d["contact"]["angled_outward_m"] == 0.1712
    assert d["contact"]["measured_on"] == [str(rendered)] and "--write-sidecar" in d["contact"]["command"]
    assert LineMarkRuntime.load(onnx).contact_angled_outward_m == d["contact"]["angled_outward_m"]
    # the CLI refuses the flag, and a model, without the network
    assert main([str(rendered), "--no-progress", "--write-sidecar"]) == 2
    assert "needs --perception net" in capsys.readouterr().err
    assert main([str(rendered), "--no-progress", "--model", str(onnx)]) == 2
    assert "needs --perception net" in capsys.readouterr().err


def test_the_refiners_cars_give_their_own_angled_shift():
    from linemark.eval.contact import _held_cars

    # (angled?, signed lateral error m): three angled cars 0.05 m inward at the median, two others
    h = _held_cars([(True, -0.02), (True, -0.05), (True, -0.18), (False, 0.01), (False, 0.30)], shift_in_use=0.05)
    assert h["cars"] == 5 and h["angled"]["cars"] == 3
    assert h["median_error_m"] == pytest.approx(-0.02)
    assert h["within_tol_share"] == pytest.approx(3 / 5)
    g = h["angled"]
    assert g["median_error_m"] == pytest.approx(-0.05) and g["suggested_contact_refined_outward_m"] == pytest.approx(0.05)
    assert g["within_tol_share"] == pytest.approx(2 / 3) and g["within_tol_share_after"] == pytest.approx(1.0)
    assert h["within_tol_share_after"] == pytest.approx(4 / 5)
    # cars landing outward suggest no shift (never an inward one)
    assert _held_cars([(True, 0.1)])["angled"]["suggested_contact_refined_outward_m"] == 0.0
    assert _held_cars([]) == {"cars": 0, "angled": {"cars": 0}}
