"""Orientation analysis, section 3.4.1, Eqs. (3.1)-(3.4): Gabor bank -> M, O, H.

The real part of a Gabor bank (wavelengths ``{2, 2.5, 3, 3.5, 4}`` px, 18 orientations) filters the
HSV value ``V`` and saturation ``S``; ``F = |K * V| + |K * S|`` (Eq. 3.1), ``M = max F`` (3.2),
``O`` its orientation (3.3), ``H = M > tau`` (3.4).

Speed: both channels go through one complex FFT (``V + iS``: a real kernel keeps the two apart in
the real and imaginary parts), two kernels share one forward FFT (a centred Gabor kernel has a real
spectrum), each kernel costs one inverse FFT, and only the bounding box of the analysed region is
filtered. Scale: the thesis's wavelengths are for its photos; when the face is
larger than ``reference_face_px`` the box is first resized by ``1/k`` (``k = face / reference``),
which is the same as scaling every wavelength by ``k`` but costs the same at any resolution, so
the stage grows at most linearly with the pixel count (the resize).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import cv2
import numpy as np
import scipy.fft

__all__ = ["WAVELENGTHS", "OrientationMaps", "gabor_kernels", "orientation_maps", "orientation_difference"]

log = logging.getLogger(__name__)

#: The thesis's Gabor wavelengths, pixels at the reference face size.
WAVELENGTHS = (2.0, 2.5, 3.0, 3.5, 4.0)


@dataclass(frozen=True)
class OrientationMaps:
    """Eqs. (3.2)-(3.4) on the analysed box, at the working resolution.

    A working pixel ``(u, v)`` covers the photo point ``x = x0 + (u + 0.5) k - 0.5`` (same for y).

    Attributes
    ----------
    response : (hb, wb) float32
        ``M``, Eq. (3.2), in units of V/S contrast (kernels have unit positive lobe).
    orientation : (hb, wb) float32
        ``O``, Eq. (3.3): hair direction in ``[0, pi)`` radians, from image +x toward +y (down),
        refined between the bank's 10-degree steps by a parabola through the three best.
    hair : (hb, wb) bool
        ``H``, Eq. (3.4), already restricted to the analysed region.
    region : (hb, wb) bool
        Pixels analysed (face and beard zone minus eyes, mouth, lips and glasses).
    origin : (int, int)
        ``(x0, y0)`` of the box in the photo.
    scale : float
        ``k``: photo pixels per working pixel (>= 1).
    threshold : float
        ``tau`` used.
    """

    response: np.ndarray
    orientation: np.ndarray
    hair: np.ndarray
    region: np.ndarray
    origin: tuple[int, int]
    scale: float
    threshold: float

    def to_photo(self, uv: np.ndarray) -> np.ndarray:
        """Working ``(u, v)`` coordinates -> photo ``(x, y)``; ``(n, 2)`` float."""
        return (np.asarray(uv, float) + 0.5) * self.scale - 0.5 + np.asarray(self.origin, float)

    def to_work(self, xy: np.ndarray) -> np.ndarray:
        """Photo ``(x, y)`` -> working ``(u, v)``; ``(n, 2)`` float."""
        return (np.asarray(xy, float) - np.asarray(self.origin, float) + 0.5) / self.scale - 0.5

    def full_resolution(self, image: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
        """Paste a working-resolution map into a photo-sized array (nearest neighbour)."""
        h, w = shape
        out = np.zeros((h, w), image.dtype)
        x0, y0 = self.origin
        hb = int(round(image.shape[0] * self.scale))
        wb = int(round(image.shape[1] * self.scale))
        big = cv2.resize(image.astype(np.uint8) if image.dtype == bool else image, (wb, hb),
                         interpolation=cv2.INTER_NEAREST)
        if image.dtype == bool:
            big = big.astype(bool)
        y1, x1 = min(h, y0 + hb), min(w, x0 + wb)
        out[y0:y1, x0:x1] = big[: y1 - y0, : x1 - x0]
        return out


def gabor_kernels(wavelength: float, orientations: int = 18, *, gamma: float = 0.5,
                  sigma_ratio: float = 0.56) -> np.ndarray:
    """Real Gabor kernels tuned to lines of one wavelength, one per orientation.

    Parameters
    ----------
    wavelength : float
        ``lambda`` in pixels.
    orientations : int
        Number of directions over ``[0, pi)``; kernel ``j`` answers to hairs at ``j pi / n``.
    gamma : float
        Aspect ratio (< 1: the envelope is longer along the hair than across it).
    sigma_ratio : float
        ``sigma / lambda`` (0.56: one-octave bandwidth).

    Returns
    -------
    (orientations, k, k) float64
        Zero-mean kernels, each scaled to a unit positive lobe.
    """
    if wavelength <= 0 or orientations < 1:
        raise ValueError("wavelength must be > 0 and orientations >= 1")
    sigma = sigma_ratio * wavelength
    half = int(np.ceil(3.0 * sigma / gamma))
    out = []
    for j in range(orientations):
        hair_angle = j * np.pi / orientations
        # OpenCV's theta is the normal of the stripes: a hair along a has its normal at a + 90 deg.
        k = cv2.getGaborKernel((2 * half + 1, 2 * half + 1), sigma, hair_angle + np.pi / 2, wavelength,
                               gamma, 0.0, ktype=cv2.CV_64F)
        k = k - k.mean()
        out.append(k / k[k > 0].sum())
    return np.stack(out)


def orientation_difference(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Unsigned difference of two line orientations (period pi), radians in ``[0, pi/2]``."""
    d = np.abs(np.asarray(a) - np.asarray(b)) % np.pi
    return np.minimum(d, np.pi - d)


def _hsv(rgb: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    hsv = cv2.cvtColor(np.ascontiguousarray(rgb, np.float32), cv2.COLOR_RGB2HSV)
    return hsv[..., 2], hsv[..., 1]


def _ridge(m: np.ndarray, o: np.ndarray, ratio: float, lobe_ratio: float, reach: int,
           tip_ratio: float, tip_reach: int) -> np.ndarray:
    """Non-maximum suppression across the hair direction, the side-lobe and the tip tests.

    A pixel is kept when ``M`` there is at least ``ratio`` times ``M`` one pixel to either side
    across its orientation, at least ``lobe_ratio`` times ``M`` up to ``reach`` pixels across (the
    bank's side lobes make weaker ridges beside every hair), and at least ``tip_ratio`` times the
    ``M`` up to ``tip_reach`` pixels along it on either side (the bank's answer runs on past a tip,
    halving at the tip itself and fading beyond).
    """
    h, w = m.shape
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    cx, cy = np.cos(o).astype(np.float32), np.sin(o).astype(np.float32)
    keep = np.ones((h, w), bool)

    def at(dx, dy):
        return cv2.remap(m, xx + dx, yy + dy, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)

    for d in range(1, reach + 1):
        for sgn in (1.0, -1.0):
            keep &= m >= (ratio if d == 1 else lobe_ratio) * at(-sgn * d * cy, sgn * d * cx)
    for sgn in (1.0, -1.0):
        ahead = np.zeros_like(m)
        for d in range(2, tip_reach + 1):
            np.maximum(ahead, at(sgn * d * cx, sgn * d * cy), out=ahead)
        keep &= m >= tip_ratio * ahead
    return keep


def orientation_maps(pixels: np.ndarray, region: np.ndarray, *, face_px: float, threshold: float = 0.015,
                     reference: np.ndarray | None = None, threshold_factor: float = 2.5,
                     wavelengths=WAVELENGTHS, orientations: int = 18,
                     reference_face_px: float = 700.0, ridge_ratio: float = 0.9, lobe_ratio: float = 0.5,
                     tip_ratio: float = 0.55, polarity: str = "auto",
                     workers: int = 1) -> OrientationMaps:
    """Compute ``M``, ``O`` and ``H`` (Eqs. 3.1-3.4) over a region of a photo.

    Parameters
    ----------
    pixels : (h, w, 3) float
        RGB photo in [0, 1].
    region : (h, w) bool
        Pixels to analyse (others get ``M = 0``).
    face_px : float
        Face size in photo pixels (the landmark box diagonal); sets the scale ``k``.
    threshold : float
        ``tau`` of Eq. (3.4), in V/S contrast units (the least ``tau`` when ``reference`` is given).
    reference : (h, w) bool, optional
        Bare-skin pixels (analysed too, never hair): ``tau`` becomes at least ``threshold_factor``
        times their median ``M``, so the threshold follows the photo's skin texture, contrast and
        noise (a dark beard on dark skin answers far less than on pale skin).
    threshold_factor : float
    wavelengths : sequence of float
        Bank wavelengths at the reference face size.
    orientations : int
        Bank directions over 180 degrees.
    reference_face_px : float
        Face size at which the thesis's wavelengths apply unchanged.
    ridge_ratio : float
        A hair pixel's ``M`` is at least this fraction of ``M`` one pixel to either side across
        its orientation (non-maximum suppression: H is the hairs' centre lines, not the bank's
        blur of them; below 1 keeps lines two pixels wide where the peak falls between pixels).
    lobe_ratio : float
        Ridges weaker than this fraction of ``M`` within ``0.75 max(wavelengths)`` pixels across
        them are the bank's side lobes beside a hair, not hairs.
    tip_ratio : float
        Pixels whose ``M`` is below this fraction of ``M`` up to ``1.5 max(wavelengths)`` pixels
        ahead along the hair are past a tip.
    polarity : {"auto", "dark", "light"}
        Keep hairs darker or lighter than their surroundings (the V response's sign at the
        strongest kernel); "auto" takes the polarity with the larger total ``M``.
    workers : int
        FFT threads.

    Returns
    -------
    OrientationMaps
    """
    region = np.asarray(region, bool)
    reference = np.zeros_like(region) if reference is None else (np.asarray(reference, bool) & ~region)
    if pixels.ndim != 3 or pixels.shape[:2] != region.shape:
        raise ValueError(f"pixels {pixels.shape} and region {region.shape} do not match")
    k = max(1.0, float(face_px) / reference_face_px)
    if not region.any():
        empty = np.zeros((1, 1), np.float32)
        return OrientationMaps(empty, empty, empty.astype(bool), empty.astype(bool), (0, 0), k, threshold)
    margin = int(np.ceil(3 * max(wavelengths) * k))
    (x0, y0), crop, reg, ref = _analysis_box(pixels, region, reference, margin, k)
    v, s = _hsv(crop)
    kernels = [gabor_kernels(lam, orientations) for lam in wavelengths]
    per_theta, dark = _bank_responses(v, s, kernels, orientations, workers)
    m, o = _strongest_orientation(per_theta)
    if ref.any():
        threshold = max(threshold, threshold_factor * float(np.median(m[ref])))
    m = np.where(reg, m, 0.0).astype(np.float32)
    hair = _hair_pixels(m, o, dark, reg, threshold, polarity, ridge_ratio, lobe_ratio, tip_ratio, max(wavelengths))
    log.debug("orientation maps: box %dx%d at k=%.2f, %d hair pixels", v.shape[1], v.shape[0], k, int(hair.sum()))
    return OrientationMaps(m, o.astype(np.float32), hair, reg, (int(x0), int(y0)), k, float(threshold))


def _hair_pixels(m: np.ndarray, o: np.ndarray, dark: np.ndarray, region: np.ndarray, threshold: float,
                 polarity: str, ridge_ratio: float, lobe_ratio: float, tip_ratio: float,
                 longest: float) -> np.ndarray:
    """``H`` (Eq. 3.4) ``(hb, wb) bool``: ``M > tau`` in the region, of the winning polarity, on
    the ridge of ``M`` (``longest``: the bank's largest wavelength, working pixels)."""
    # |K * V| also answers beside a line (the kernels' negative lobes, and the main lobe's own
    # width): like Canny, a pixel is hair only on the ridge of M across its own orientation.
    reach = int(np.ceil(0.75 * longest))
    candidate = (m > threshold) & region
    # The side lobes answer with the opposite sign: hairs darker than the skin (or, for white
    # beards, lighter) win a vote weighted by M^3 (two side lobes per hair, each weaker than it)
    # and only that polarity is kept.
    if polarity == "auto":
        w3 = m[candidate].astype(np.float64) ** 3
        vote = float(np.sum(np.where(dark[candidate], w3, -w3)))
    else:
        vote = 1.0 if polarity == "dark" else -1.0
    return candidate & (dark if vote >= 0 else ~dark) & _ridge(m, o, ridge_ratio, lobe_ratio, reach, tip_ratio,
                                                              int(np.ceil(1.5 * longest)))


def _analysis_box(pixels: np.ndarray, region: np.ndarray, reference: np.ndarray, margin: int, k: float):
    """The bounding box of ``region | reference`` grown by ``margin``, at ``1/k`` scale.

    Returns ``(x0, y0)``, the crop ``(hb, wb, 3) float``, and the region and reference masks
    ``(hb, wb) bool`` in it.
    """
    h, w = region.shape
    ys, xs = np.nonzero(region | reference)
    x0, y0 = max(0, xs.min() - margin), max(0, ys.min() - margin)
    x1, y1 = min(w, xs.max() + 1 + margin), min(h, ys.max() + 1 + margin)
    crop = pixels[y0:y1, x0:x1]
    reg = region[y0:y1, x0:x1]
    ref = reference[y0:y1, x0:x1]
    if k > 1.0:
        size = (max(1, int(round((x1 - x0) / k))), max(1, int(round((y1 - y0) / k))))
        crop = cv2.resize(np.ascontiguousarray(crop, np.float32), size, interpolation=cv2.INTER_AREA)
        reg = cv2.resize(reg.astype(np.uint8), size, interpolation=cv2.INTER_NEAREST).astype(bool)
        ref = cv2.resize(ref.astype(np.uint8), size, interpolation=cv2.INTER_NEAREST).astype(bool)
    return (x0, y0), crop, reg, ref


def _bank_responses(v: np.ndarray, s: np.ndarray, kernels: list[np.ndarray], orientations: int,
                    workers: int) -> tuple[np.ndarray, np.ndarray]:
    """Eq. (3.1) for the whole bank: ``F`` per orientation ``(orientations, hb, wb) float32`` (the
    largest over the wavelengths), and where the strongest answer of all is a line darker than its
    sides ``(hb, wb) bool``."""
    hb, wb = v.shape
    pad = max(kk.shape[-1] for kk in kernels) // 2
    shape = (scipy.fft.next_fast_len(hb + 2 * pad), scipy.fft.next_fast_len(wb + 2 * pad))
    signal = np.zeros(shape, np.complex64)
    # Reflect-pad so the box border does not ring.
    padded = cv2.copyMakeBorder(np.dstack([v, s]), pad, pad, pad, pad, cv2.BORDER_REFLECT)
    signal[: hb + 2 * pad, : wb + 2 * pad] = padded[..., 0] + 1j * padded[..., 1]
    spectrum = scipy.fft.fft2(signal, workers=workers)
    per_theta = np.zeros((orientations, hb, wb), np.float32)
    best = np.zeros((hb, wb), np.float32)
    dark = np.zeros((hb, wb), bool)
    jobs = [(bank, j) for bank in kernels for j in range(orientations)]
    for start in range(0, len(jobs), 2):
        pair = jobs[start: start + 2]
        # A centred Gabor kernel is real and even, so its spectrum is real: one FFT of
        # k1 + i k2 gives both spectra as its real and imaginary parts.
        both = np.zeros(shape, np.complex64)
        for unit, (bank, j) in zip((1.0, 1j), pair):
            kh = bank.shape[-1] // 2
            kernel = np.zeros(shape, np.float32)
            kernel[: bank.shape[1], : bank.shape[2]] = bank[j]
            both += unit * np.roll(kernel, (-kh, -kh), axis=(0, 1))
        spectra = scipy.fft.fft2(both, workers=workers)
        for part, (bank, j) in zip((spectra.real, spectra.imag), pair):
            resp = scipy.fft.ifft2(spectrum * part, workers=workers)[pad: pad + hb, pad: pad + wb]
            f = np.abs(resp.real) + np.abs(resp.imag)  # Eq. (3.1)
            np.maximum(per_theta[j], f, out=per_theta[j])
            up = f > best
            best[up] = f[up]
            dark[up] = resp.real[up] < 0
    return per_theta, dark


def _strongest_orientation(per_theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``M`` (Eq. 3.2) and ``O`` (Eq. 3.3) ``(hb, wb)``: the best kernel's answer and its direction,
    refined between the bank's steps by a parabola through the best and its two neighbours."""
    orientations = per_theta.shape[0]
    arg = np.argmax(per_theta, axis=0)
    m = np.take_along_axis(per_theta, arg[None], axis=0)[0]
    prev = np.take_along_axis(per_theta, ((arg - 1) % orientations)[None], axis=0)[0]
    nxt = np.take_along_axis(per_theta, ((arg + 1) % orientations)[None], axis=0)[0]
    denom = prev - 2 * m + nxt
    offset = np.where(denom < -1e-9, 0.5 * (prev - nxt) / np.where(denom < -1e-9, denom, -1.0), 0.0)
    o = ((arg + np.clip(offset, -0.5, 0.5)) * (np.pi / orientations)) % np.pi
    return m, o
