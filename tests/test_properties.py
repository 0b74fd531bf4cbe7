"""Properties of the array-taking helpers, over the dtypes they accept and sizes from empty to large.

Each test states an invariant that a wrong implementation breaks (shape, dtype, unit length,
idempotence, a known value, an equivariance), in the manner of scikit-image's tests: the same
assertion for every dtype and size instead of one golden example.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from lifelike.face.regions import grow_mask
from lifelike.io.images import encode_png, load_photo
from lifelike.render import face_normals, interpolate, rasterize, vertex_normals
from lifelike.render.sh import sh_basis, shading
from lifelike.render.texture import decode_normal_map, sample
from lifelike.rig.smoothing import TVSmoother
from lifelike.vectors import unit_rows
from lifelike.video.smoothing import OneEuro, one_euro, smooth_rotations

SIZES = [0, 1, 7, 500]  # empty, one, odd, large-ish
FLOATS = [np.float32, np.float64]


def _tolerance(dtype) -> float:
    return 1e-5 if np.dtype(dtype) == np.float32 else 1e-12


def _vectors(rng, n: int, dtype, width: int = 3) -> np.ndarray:
    """``(n, width)`` vectors of ``dtype``: integers from 0 to 255, floats around 0, one zero row."""
    if np.issubdtype(dtype, np.integer):
        a = rng.integers(0, 256, (n, width)).astype(dtype)
    else:
        a = rng.normal(size=(n, width)).astype(dtype)
    if n > 1:
        a[n // 2] = 0
    return a


def _sheet(nx: int, ny: int, origin=(0.5, 0.5), spacing: float = 1.0):
    """A flat ``nx`` by ``ny`` quad sheet in image space (two triangles a quad, facing the camera)."""
    xs, ys = np.meshgrid(np.arange(nx + 1) * spacing + origin[0], np.arange(ny + 1) * spacing + origin[1])
    vertices = np.c_[xs.ravel(), ys.ravel(), np.zeros(xs.size)]
    k = np.arange(xs.size).reshape(ny + 1, nx + 1)
    a, b, c, d = k[:-1, :-1].ravel(), k[:-1, 1:].ravel(), k[1:, 1:].ravel(), k[1:, :-1].ravel()
    return vertices, np.concatenate([np.stack([a, c, b], 1), np.stack([a, d, c], 1)])


# --- lifelike.vectors ---------------------------------------------------------------------------

@pytest.mark.parametrize("dtype", [np.float32, np.float64, np.uint8, np.int64])
@pytest.mark.parametrize("n", SIZES)
@pytest.mark.parametrize("width", [2, 3])
def test_unit_rows_gives_unit_vectors_along_the_input_and_zero_for_zero(dtype, n, width):
    a = _vectors(np.random.default_rng(n), n, dtype, width)
    u = unit_rows(a)
    assert u.shape == a.shape
    assert u.dtype == (a.dtype if a.dtype.kind == "f" else np.float64)
    length = np.linalg.norm(a.astype(np.float64), axis=-1)
    tol = _tolerance(u.dtype)
    assert np.allclose(np.linalg.norm(u, axis=-1), np.where(length > 0, 1.0, 0.0), atol=tol)
    # Same direction: u . a = |a|, and a unit vector is its own unit vector (idempotence).
    assert np.allclose(np.sum(u * a.astype(np.float64), axis=-1), length, rtol=10 * tol, atol=10 * tol)
    assert np.allclose(unit_rows(u), u, atol=tol)


@pytest.mark.parametrize("dtype", FLOATS)
def test_unit_rows_keeps_leading_axes_and_zeroes_nan_rows(dtype):
    a = np.random.default_rng(0).normal(size=(4, 5, 3)).astype(dtype)
    a[1, 2] = np.nan
    u = unit_rows(a)
    assert u.shape == (4, 5, 3) and u.dtype == dtype
    assert np.array_equal(u[1, 2], np.zeros(3))
    assert np.allclose(u[0], unit_rows(a[0]))  # each vector on its own


# --- lifelike.face.regions.grow_mask ------------------------------------------------------------

def _grown_by_brute_force(mask: np.ndarray, radius: float) -> np.ndarray:
    ys, xs = np.nonzero(mask)
    if ys.size == 0 or radius <= 0:
        return mask.copy()
    gy, gx = np.mgrid[0:mask.shape[0], 0:mask.shape[1]]
    d2 = (gy[..., None] - ys) ** 2 + (gx[..., None] - xs) ** 2
    return d2.min(axis=-1) <= radius ** 2


@pytest.mark.parametrize("dtype", [bool, np.uint8, np.float64])
@pytest.mark.parametrize("shape", [(0, 0), (1, 1), (7, 5), (48, 64)])
@pytest.mark.parametrize("radius", [0.0, 1.0, 2.5, 6.0])
def test_grow_mask_keeps_exactly_the_pixels_within_the_radius(dtype, shape, radius):
    rng = np.random.default_rng(sum(shape))
    mask = rng.random(shape) < 0.03
    if mask.size:
        mask.flat[mask.size // 2] = True
    given = mask.astype(dtype)
    out = grow_mask(given, radius)
    assert out.shape == shape and out.dtype == bool
    assert np.array_equal(out, _grown_by_brute_force(mask, radius))
    assert np.array_equal(given, mask.astype(dtype))  # the input is left alone
    assert not np.shares_memory(out, given)


def test_grow_mask_is_monotone_and_composes_for_a_single_pixel():
    mask = np.zeros((41, 41), bool)
    mask[20, 20] = True
    small, large = grow_mask(mask, 3.0), grow_mask(mask, 7.0)
    assert np.all(small <= large) and np.all(mask <= small)
    # A pixel grown by r holds the lattice points of the disc of radius r: 29 for r = 3.
    assert small.sum() == 29
    assert np.array_equal(small, small[::-1]) and np.array_equal(small, small.T)  # the disc's symmetries


# --- lifelike.render ----------------------------------------------------------------------------

@pytest.mark.parametrize("vertex_dtype", FLOATS)
@pytest.mark.parametrize("index_dtype", [np.int32, np.int64, np.uint16])
@pytest.mark.parametrize("quads", [(0, 0), (1, 1), (7, 3), (40, 30)])
def test_normals_of_a_sheet_face_the_camera_and_turn_with_it(vertex_dtype, index_dtype, quads):
    vertices, triangles = _sheet(*quads)
    vertices, triangles = vertices.astype(vertex_dtype), triangles.astype(index_dtype)
    fn, vn = face_normals(vertices, triangles), vertex_normals(vertices, triangles)
    assert fn.shape == (len(triangles), 3) and vn.shape == (len(vertices), 3)
    assert fn.dtype == vn.dtype == np.float64
    assert np.allclose(fn, [0, 0, -1])  # toward the camera, -z
    assert np.allclose(vn, [0, 0, -1] if len(triangles) else 0.0)  # a lone vertex has none
    # Normals turn with the mesh and do not depend on its scale.
    turn = Rotation.from_euler("xyz", [0.3, -0.5, 1.1]).as_matrix()
    moved = 2.5 * vertices.astype(np.float64) @ turn.T
    assert np.allclose(vertex_normals(moved, triangles), vn @ turn.T, atol=1e-12)
    assert np.allclose(face_normals(moved, triangles), fn @ turn.T, atol=1e-12)


def test_a_vertex_in_no_triangle_has_a_zero_normal():
    vertices, triangles = _sheet(2, 2)
    vertices = np.vstack([vertices, [[9.0, 9.0, 0.0]]])
    assert np.array_equal(vertex_normals(vertices, triangles)[-1], np.zeros(3))


@pytest.mark.parametrize("size", [(1, 1), (7, 5), (64, 48)])
@pytest.mark.parametrize("dtype", FLOATS)
def test_a_sheet_over_the_image_covers_every_pixel_once_in_any_float_dtype(size, dtype):
    width, height = size
    # Corners off the pixel grid (at -0.5 + multiples of 1/4 px: exact in float32 and float64).
    vertices, triangles = _sheet(width, height, origin=(-0.25, -0.25))
    vertices[:, 2] = 3.0 + 0.5 * vertices[:, 0]
    frags = rasterize(vertices.astype(dtype), triangles, width, height)
    reference = rasterize(vertices, triangles, width, height)
    assert frags.triangle.shape == (height, width) and frags.barycentric.shape == (height, width, 3)
    assert np.all(frags.triangle >= 0)
    assert np.array_equal(frags.triangle, reference.triangle) and np.array_equal(frags.depth, reference.depth)
    assert np.allclose(frags.barycentric.sum(axis=2), 1.0)
    # Depth is the plane z = 3 + x / 2 at each pixel centre; interpolation reproduces it and constants.
    x = np.arange(width)[None, :].repeat(height, 0)
    assert np.allclose(frags.depth, 3.0 + 0.5 * x)
    assert np.allclose(interpolate(frags, vertices[:, 2]), frags.depth)
    assert np.allclose(interpolate(frags, np.ones((len(vertices), 2), dtype)), 1.0)


@pytest.mark.parametrize("size", [(1, 1), (7, 5)])
def test_an_empty_mesh_covers_nothing(size):
    frags = rasterize(np.zeros((0, 3)), np.zeros((0, 3), np.int64), *size)
    assert frags.triangle.shape == size[::-1] and np.all(frags.triangle == -1) and np.all(np.isinf(frags.depth))
    assert np.array_equal(interpolate(frags, np.zeros(0)), np.zeros(size[::-1]))


@pytest.mark.parametrize("dtype", FLOATS)
@pytest.mark.parametrize("shape", [(0,), (1,), (7,), (5, 9), (500,)])
def test_sh_bands_hold_their_addition_theorem_values(dtype, shape):
    """Per band l, the squares of ``Y_lm`` over m sum to ``(2l + 1) / (4 pi)`` on the unit sphere."""
    normals = unit_rows(np.random.default_rng(len(shape)).normal(size=shape + (3,))).astype(dtype)
    basis = sh_basis(normals)
    assert basis.shape == shape + (9,) and basis.dtype == np.float64
    squares = basis ** 2
    tol = 10 * _tolerance(dtype)
    for band, (a, b) in enumerate([(0, 1), (1, 4), (4, 9)]):
        assert np.allclose(squares[..., a:b].sum(axis=-1), (2 * band + 1) / (4 * np.pi), atol=tol)
    # An ambient light (the constant term only) shades every normal alike.
    ambient = np.zeros((3, 9))
    ambient[:, 0] = [1.0, 2.0, 3.0]
    out = shading(normals, ambient)
    assert out.shape == shape + (3,) and out.dtype == np.float64
    assert np.allclose(out, np.array([1.0, 2.0, 3.0]) * 0.5 / np.sqrt(np.pi))


@pytest.mark.parametrize("dtype", [np.uint8, np.float32, np.float64])
@pytest.mark.parametrize("shape", [(2, 2), (5, 7), (32, 48)])
def test_texture_sample_returns_texels_at_their_centres(dtype, shape):
    h, w = shape
    rng = np.random.default_rng(h * w)
    image = rng.integers(0, 256, (h, w, 3)).astype(dtype)
    i, j = np.mgrid[0:h, 0:w]
    uv = np.stack([(j + 0.5) / w, (i + 0.5) / h], axis=-1)
    got = sample(image, uv)
    assert got.shape == (h, w, 3) and got.dtype == np.float64
    assert np.allclose(got, image)
    assert sample(image, np.zeros((0, 2))).shape == (0, 3)
    # Between two texels: their mean; beyond the border: the border texel (clamped).
    assert np.allclose(sample(image, [(1.0 / w, 0.5 / h)]), (image[0, 0] + image[0, 1].astype(float)) / 2)
    assert np.allclose(sample(image, [(-3.0, 9.0)]), image[-1, 0])


@pytest.mark.parametrize("dtype", [np.uint8, np.float64])
@pytest.mark.parametrize("shape", [(1, 1), (5, 3), (64, 64)])
def test_a_decoded_normal_map_is_unit_and_flat_blue_is_straight_out(dtype, shape):
    rgb = np.random.default_rng(shape[0]).integers(0, 256, shape + (3,)).astype(np.uint8)
    rgb[0, 0] = (128, 128, 255)
    given = rgb if dtype == np.uint8 else rgb / 255.0
    n = decode_normal_map(given)
    assert n.shape == shape + (3,) and n.dtype == np.float64
    assert np.allclose(np.linalg.norm(n, axis=-1), 1.0)  # 2 c - 1 is never zero for 8-bit c
    assert np.allclose(n[0, 0], unit_rows(np.array([1 / 255, 1 / 255, 1.0])))
    assert np.allclose(decode_normal_map(given, green_up=False), n * [1, -1, 1])


# --- lifelike.io.images: PNG round trip ---------------------------------------------------------

@pytest.mark.parametrize("shape", [(32, 32), (33, 35), (48, 64)])  # from the smallest photo loaded
@pytest.mark.parametrize("kind", ["uint8", "uint16", "grey", "bool", "float8", "float16"])
def test_png_round_trip_keeps_the_pixels(tmp_path, shape, kind):
    rng = np.random.default_rng(sum(shape))
    rgb = rng.random(shape + (3,))
    image, bits, expected, tol = {
        "uint8": ((rgb * 255).astype(np.uint8), 8, (rgb * 255).astype(np.uint8) / 255, 1e-7),
        "uint16": ((rgb * 65535).astype(np.uint16), 8, (rgb * 65535).astype(np.uint16) / 65535, 1e-7),
        "grey": ((rgb[..., 0] * 255).astype(np.uint8), 8,
                 np.repeat(((rgb[..., :1] * 255).astype(np.uint8)) / 255, 3, axis=2), 1e-7),
        "bool": (rgb[..., 0] > 0.5, 8, np.repeat(rgb[..., :1] > 0.5, 3, axis=2).astype(float), 0.0),
        "float8": (rgb.astype(np.float32), 8, np.round(rgb * 255) / 255, 1e-6),
        "float16": (rgb, 16, rgb, 0.5 / 65535 + 1e-6),
    }[kind]
    data = encode_png(image, bits=bits)
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    path = tmp_path / "image.png"
    path.write_bytes(data)
    photo = load_photo(path)
    assert photo.pixels.dtype == np.float32 and photo.pixels.shape == shape + (3,)
    assert photo.original_size == (shape[1], shape[0])
    assert np.abs(photo.pixels - expected).max() <= tol
    # Encoding is deterministic and a decoded 8-bit image encodes to the same bytes again.
    assert encode_png(image, bits=bits) == data
    if kind == "uint8":
        assert encode_png(photo.pixels) == data


@pytest.mark.parametrize("shape", [(1, 1), (31, 40), (7, 5, 3)])
def test_a_png_too_small_for_a_face_is_refused_by_name(tmp_path, shape):
    from lifelike.errors import InputFileError

    path = tmp_path / "tiny.png"
    path.write_bytes(encode_png(np.zeros(shape, np.uint8)))
    with pytest.raises(InputFileError, match="tiny.png: the image is only"):
        load_photo(path)


# --- lifelike.video.smoothing -------------------------------------------------------------------

@pytest.mark.parametrize("dtype", [np.float32, np.float64, np.uint8])
@pytest.mark.parametrize("frames", SIZES)
def test_one_euro_stays_in_range_keeps_constants_and_filters_columns_alone(dtype, frames):
    rng = np.random.default_rng(frames)
    values = (rng.random((frames, 3)) * 200).astype(dtype)
    times = np.arange(frames) / 30.0
    params = OneEuro(min_cutoff=1.0, beta=0.5)
    out = one_euro(values, times, params)
    assert out.shape == (frames, 3) and out.dtype == np.float64
    if frames == 0:
        return
    x = values.astype(np.float64)
    assert np.array_equal(out[0], x[0])  # the first frame is kept
    # Each output is a blend of the previous output and the new sample, so it stays in range.
    assert np.all(out >= x.min(axis=0) - 1e-9) and np.all(out <= x.max(axis=0) + 1e-9)
    assert np.allclose(np.hstack([one_euro(x[:, [k]], times, params) for k in range(3)]), out)
    constant = np.full((frames, 2), 7.0, dtype)
    assert np.array_equal(one_euro(constant, times, params), np.full((frames, 2), 7.0))


def test_one_euro_without_beta_is_the_first_order_low_pass_and_restarts_after_a_gap():
    params = OneEuro(min_cutoff=2.0, beta=0.0, max_gap_s=0.5)
    times = np.array([0.0, 0.1, 0.2, 1.0, 1.1])  # a 0.8 s gap before the fourth frame
    values = np.array([[0.0], [1.0], [1.0], [5.0], [4.0]])
    a = 1.0 / (1.0 + 1.0 / (2.0 * np.pi * 2.0 * 0.1))  # the smoothing factor at 2 Hz, 0.1 s steps
    first = a * 1.0
    expected = [0.0, first, first + a * (1.0 - first), 5.0, 5.0 + a * (4.0 - 5.0)]
    assert np.allclose(one_euro(values, times, params)[:, 0], expected)


@pytest.mark.parametrize("frames", SIZES)
def test_smoothed_rotations_are_rotations_and_a_still_head_stays_still(frames):
    rng = np.random.default_rng(frames)
    rotations = Rotation.from_rotvec(rng.normal(scale=0.2, size=(frames, 3))).as_matrix().reshape(frames, 3, 3)
    times = np.arange(frames) / 30.0
    out = smooth_rotations(rotations, times)
    assert out.shape == (frames, 3, 3) and out.dtype == np.float64
    assert np.allclose(out @ out.transpose(0, 2, 1), np.eye(3), atol=1e-9)
    assert np.allclose(np.linalg.det(out), 1.0)
    still = np.repeat(Rotation.from_euler("y", 0.4).as_matrix()[None], frames, axis=0)
    assert np.allclose(smooth_rotations(still, times), still, atol=1e-9)


# --- lifelike.rig.smoothing.TVSmoother (Eq. 4.8) ------------------------------------------------

@pytest.fixture(scope="module", params=[(1, 1), (7, 5), (30, 30)], ids=["one-quad", "odd", "large"])
def smoother(request):
    vertices, triangles = _sheet(*request.param)
    fixed = np.array([0, len(vertices) - 1])
    return TVSmoother(triangles, len(vertices), iterations=3, sweeps=2, fixed=fixed), triangles, fixed


def _roughness(d: np.ndarray, triangles: np.ndarray) -> float:
    edges = np.concatenate([triangles[:, [0, 1]], triangles[:, [1, 2]], triangles[:, [2, 0]]])
    return float(np.linalg.norm(d[edges[:, 0]] - d[edges[:, 1]], axis=1).sum())


@pytest.mark.parametrize("dtype", FLOATS)
def test_tv_smoothing_keeps_shapes_landmarks_translations_and_scale(smoother, dtype):
    sm, triangles, fixed = smoother
    n = sm.n_vertices
    rng = np.random.default_rng(n)
    noisy = rng.normal(size=(2, n, 3)).astype(dtype)
    given = noisy.copy()
    out = sm.smooth(noisy)
    assert out.shape == (2, n, 3) and out.dtype == np.float64
    assert np.array_equal(noisy, given)  # a smoothed copy
    assert np.array_equal(out[:, fixed], noisy[:, fixed].astype(np.float64))  # the landmarks stay
    assert np.allclose(np.stack([sm.smooth(noisy[k]) for k in range(2)]), out)  # one shape at a time
    # Eq. (4.8) is 1-homogeneous: scaling a shape scales its smoothed shape.
    assert np.allclose(sm.smooth(3.0 * noisy.astype(np.float64)), 3.0 * out, atol=1e-9)
    # A rigid shift has no variation to remove; zero stays zero; an empty stack stays empty.
    shift = np.broadcast_to(np.array([0.2, -1.0, 0.5], dtype), (n, 3))
    assert np.allclose(sm.smooth(shift), shift)
    assert np.array_equal(sm.smooth(np.zeros((n, 3), dtype)), np.zeros((n, 3)))
    assert sm.smooth(np.zeros((0, n, 3), dtype)).shape == (0, n, 3)
    if n > 8:  # a mesh with interior vertices: the noise loses variation
        assert _roughness(out[0], triangles) < 0.95 * _roughness(noisy[0].astype(np.float64), triangles)
