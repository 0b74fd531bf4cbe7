"""Texture sampling, UV tangent frames and tangent-space normal maps (OpenGL convention)."""

import numpy as np

from lifelike.render import interpolate, rasterize
from lifelike.render.texture import decode_normal_map, perturb_normals, sample, tangent_frames


def _quad(n: int, size: float, *, mirror_u: bool = False):
    """An image-space grid facing the camera (z = 10), UVs u = x / size (or mirrored), v = y / size."""
    g = np.linspace(0.0, size, n)
    xx, yy = np.meshgrid(g, g)
    vertices = np.stack([xx.ravel(), yy.ravel(), np.full(xx.size, 10.0)], axis=1)
    idx = np.arange(n * n).reshape(n, n)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel()
    triangles = np.concatenate([np.stack([a, c, b], 1), np.stack([b, c, d], 1)])
    u = vertices[:, 0] / size
    uv = np.stack([1.0 - u if mirror_u else u, vertices[:, 1] / size], axis=1)
    normals = np.tile([0.0, 0.0, -1.0], (len(vertices), 1))
    return vertices, triangles, uv, normals


def test_bilinear_sample_is_exact_on_a_ramp():
    img = np.add.outer(np.arange(8.0) * 3.0, np.arange(10.0))  # value = 3 row + col
    uv = np.array([[0.55, 0.3125], [0.25, 0.75]])
    col, row = uv[:, 0] * 10 - 0.5, uv[:, 1] * 8 - 0.5
    assert np.allclose(sample(img, uv), 3 * row + col)


def test_tangents_follow_u_and_mirrored_islands_flip_the_sign():
    v, t, uv, n = _quad(5, 40.0)
    tan, sign = tangent_frames(v, t, uv, n)
    assert np.allclose(tan, [1.0, 0.0, 0.0]) and np.all(sign == sign[0])
    tan_m, sign_m = tangent_frames(v, t, _quad(5, 40.0, mirror_u=True)[2], n)
    assert np.allclose(tan_m, [-1.0, 0.0, 0.0]) and np.all(sign_m == -sign[0])


def test_a_baked_opengl_normal_map_reproduces_the_displaced_surface_normals():
    """Bake the normals of a bump (OpenGL: green = up the image) and render them back on a flat quad."""
    size, res = 64, 256
    for mirror in (False, True):
        v, t, uv, n = _quad(9, size - 1.0, mirror_u=mirror)
        # heightfield toward the camera h(x, y); the displaced surface is z = 10 - h
        ys, xs = (np.mgrid[0:res, 0:res] + 0.5) * (size - 1.0) / res
        h = 3.0 * np.exp(-((xs - 30) ** 2 + (ys - 25) ** 2) / 60.0)
        hx, hy = np.gradient(h, (size - 1.0) / res, axis=1), np.gradient(h, (size - 1.0) / res, axis=0)
        length = np.sqrt(1 + hx**2 + hy**2)
        world = np.stack([-hx, -hy, -np.ones_like(h)], -1) / length[..., None]
        # tangent space: T = +u (image +x, or -x when mirrored), B = up the image (-y), N = toward the camera
        tx = -world[..., 0] if mirror else world[..., 0]
        texture = np.stack([tx, -world[..., 1], -world[..., 2]], -1)
        if mirror:
            texture = texture[:, ::-1]
        baked = np.round((texture + 1) / 2 * 255).astype(np.uint8)
        frags = rasterize(v, t, size, size)
        tan, sign = tangent_frames(v, t, uv, n)
        pix_uv = interpolate(frags, uv)
        out = perturb_normals(interpolate(frags, n), interpolate(frags, tan),
                              np.where(interpolate(frags, sign) < 0, -1.0, 1.0),
                              sample(decode_normal_map(baked), pix_uv))
        yy, xx = np.mgrid[0:size, 0:size]
        hx_p = -6.0 * (xx - 30) / 60.0 * np.exp(-((xx - 30) ** 2 + (yy - 25) ** 2) / 60.0)
        hy_p = -6.0 * (yy - 25) / 60.0 * np.exp(-((xx - 30) ** 2 + (yy - 25) ** 2) / 60.0)
        truth = np.stack([-hx_p, -hy_p, -np.ones_like(hx_p)], -1)
        truth /= np.linalg.norm(truth, axis=-1, keepdims=True)
        inner = (slice(4, size - 4), slice(4, size - 4))
        assert frags.mask[inner].all()
        err = np.degrees(np.arccos(np.clip(np.sum(out * truth, -1), -1, 1)))[inner]
        assert np.percentile(err, 99) < 2.0, (mirror, np.percentile(err, 99))
        # a flipped green channel would tilt the bump's flanks the wrong way in y
        assert np.corrcoef(out[inner][..., 1].ravel(), truth[inner][..., 1].ravel())[0, 1] > 0.99
