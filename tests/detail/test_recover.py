"""The detail stage on synthetic ground truth: detection, depth sign and size, nothing on smooth skin."""

import numpy as np
import pytest

from lifelike.detail import DetailOptions, recover_detail
from lifelike.errors import UsageError


def _centre_depth(furrow, field):
    pts = np.round(furrow.points).astype(int)
    pts = pts[len(pts) // 4: 3 * len(pts) // 4]
    return float(np.median(field[pts[:, 1], pts[:, 0]]))


@pytest.fixture(scope="module")
def residual(furrow_scene):
    s = furrow_scene
    return recover_detail(s["image"], s["surface"], s["lighting"], s["masks"])


def test_residual_detects_every_planted_furrow(furrow_scene, residual):
    labels = furrow_scene["labels"]
    for k, f in enumerate(furrow_scene["furrows"]):
        hit = [np.mean(labels[w.pixels[:, 1], w.pixels[:, 0]] == k) for w in residual.wrinkles]
        assert max(hit, default=0) > 0.5, f"{f.name} not detected"
    # detections lie on furrows (measured: 3 of the 4 kept wrinkles; the 5 % energy-gain rule
    # drops the texture lines, which were 55 % of the detections without it)
    on = [np.mean(labels[w.pixels[:, 1], w.pixels[:, 0]] >= 0) > 0.5 for w in residual.wrinkles]
    assert np.mean(on) >= 0.7


def test_residual_depth_sign_and_magnitude(furrow_scene, residual):
    for f in furrow_scene["furrows"]:
        truth = _centre_depth(f, furrow_scene["dz"])
        got = _centre_depth(f, residual.displacement)
        assert got > 0, f"{f.name} came out as a ridge"
        # measured: 6 %, 3 %, 11 % off (one constant depth per wrinkle: 43 %, 28 %, 55 %)
        assert abs(got - truth) / truth < 0.3, f"{f.name}: {got:.2f} px vs {truth:.2f} px"
    wri = furrow_scene["labels"] >= 0
    err0 = np.mean(np.abs(furrow_scene["dz"][wri]))
    err = np.mean(np.abs(furrow_scene["dz"] - residual.displacement)[wri])
    assert err < 0.4 * err0  # measured 0.14 here; the ICT benchmark 0.4-0.5
    assert residual.energy_wrinkle < 0.5 * residual.energy_wrinkle_coarse  # measured 0.16


def test_residual_depth_fades_toward_the_ends_like_the_furrow(furrow_scene, residual):
    # the planted furrows taper as sqrt(sin(pi t)); the depth is solved per 4 mm segment of line
    for f in furrow_scene["furrows"]:
        pts = np.round(f.points).astype(int)
        n = len(pts)
        part = lambda a, b: pts[int(a * n):int(b * n)]
        depth = lambda q: float(np.median(residual.displacement[q[:, 1], q[:, 0]]))
        middle, ends = depth(part(0.4, 0.6)), 0.5 * (depth(part(0.05, 0.15)) + depth(part(0.85, 0.95)))
        assert ends < 0.8 * middle, f"{f.name}: ends {ends:.2f} px, middle {middle:.2f} px"  # measured 0.49-0.62


def test_detailed_normals_follow_the_displacement(furrow_scene, residual):
    n = residual.normals[furrow_scene["surface"].mask]
    assert np.allclose(np.linalg.norm(n, axis=1), 1.0)
    changed = np.abs(residual.displacement) > 0
    assert np.any(np.abs(residual.normals - furrow_scene["surface"].normals)[changed] > 1e-3)
    assert np.array_equal(residual.depth[~changed & furrow_scene["surface"].mask],
                          furrow_scene["surface"].depth[~changed & furrow_scene["surface"].mask])


@pytest.mark.parametrize("method", ["residual", "thesis"])
def test_no_wrinkles_on_a_flat_shaded_scene(flat_scene, method):
    s = flat_scene
    r = recover_detail(s["image"], s["surface"], s["lighting"], s["masks"], method=method)
    assert r.n_wrinkles == 0
    assert np.max(np.abs(r.displacement)) == 0.0


def test_thesis_finds_the_furrows_and_sinks_them(furrow_scene):
    s = furrow_scene
    r = recover_detail(s["image"], s["surface"], s["lighting"], s["masks"], method="thesis")
    assert r.n_wrinkles >= len(s["furrows"])
    assert r.n_dropped <= r.n_small
    assert np.all(np.abs(r.detail_map) <= 1.0 + 1e-9)
    on = [w for w in r.wrinkles if np.mean(s["labels"][w.pixels[:, 1], w.pixels[:, 0]] >= 0) > 0.8 and w.n_pixels > 30]
    assert on and np.median([w.depth for w in on]) > 0
    assert r.energy_wrinkle <= r.energy_wrinkle_coarse


def test_an_unreachable_energy_gain_keeps_no_wrinkle_and_no_relief(furrow_scene):
    s = furrow_scene
    r = recover_detail(s["image"], s["surface"], s["lighting"], s["masks"], options=DetailOptions(min_gain=1.0))
    assert r.n_wrinkles == 0 and r.n_rejected > 0
    assert np.max(np.abs(r.displacement)) == 0.0


def test_hair_mask_excludes_wrinkles(furrow_scene):
    s = furrow_scene
    hair = np.zeros(s["surface"].shape, bool)
    hair[: s["surface"].shape[0] // 2] = True  # the forehead furrow is under "hair"
    r = recover_detail(s["image"], s["surface"], s["lighting"], s["masks"], hair_mask=hair)
    assert all(not hair[w.pixels[:, 1], w.pixels[:, 0]].any() for w in r.wrinkles)
    assert np.all(r.displacement[hair] == 0)


def test_unknown_method_is_a_usage_error(flat_scene):
    s = flat_scene
    with pytest.raises(UsageError) as raised:
        recover_detail(s["image"], s["surface"], s["lighting"], s["masks"], method="magic")
    # the message names the library's parameter; a caller with flags rewrites it
    assert raised.value.parameters == ("method",)
    assert raised.value.message_for({"method": "--detail"}).startswith("--detail must be one of residual")
