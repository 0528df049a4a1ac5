"""The table model: what the empty table would look like at every pixel of this image.

Blocks are told from the table by comparing each pixel with the table's own appearance there,
not with an assumed table colour:

- **Per image**, the table is a smooth colour field: for each channel a quadratic surface in the
  image coordinates, fitted robustly (iteratively re-weighted: samples far from the fit, such as
  blocks, drop out) to a downsampled copy of the image. It follows the table's colour and the
  slow variation of the light across it.
- **With a reference image** of the cell's empty table (same camera, same size), the table is
  that image, lightly blurred, times a smooth per-channel gain fitted the same way to the ratio
  of this image to the reference: it carries the texture (wood grain, a cutting mat's grid) as
  well, and the gain absorbs a change of light since the reference was taken.

A pixel is then compared with its table colour through the per-channel ratio ``pixel / table``.
A shadow or a darker grain line makes the pixel darker in every channel alike (the ratio is
grey); a block changes the channels differently (the ratio has a colour). :func:`compare`
returns both parts: the brightness ratio and the deviation of the ratio from grey.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import cv2
import numpy as np

from service.perception.errors import ImageDecodeError

__all__ = ["OFFSET", "TableModel", "TableView", "check_background", "compare", "table_model", "tint_of"]

_STEP = 8  # downsampling of the fit
_RIDGE_6 = 1e-9 * np.eye(6)  # keeps the normal equations of a degenerate sample set solvable
OFFSET = 8.0  # added to pixel and table before dividing: dark pixels do not blow up the ratio
_OFFSET3 = (OFFSET, OFFSET, OFFSET, 0.0)


@dataclass(frozen=True)
class TableView:
    """A pixel-by-pixel comparison of an image with its table model.

    Attributes
    ----------
    table : numpy.ndarray
        ``float32`` HxWx3 BGR: the table's estimated colour at every pixel.
    brightness : numpy.ndarray
        ``float32`` HxW: the largest channel of ``pixel / table`` (1 on the table, < 1 in a shadow
        or on a dark outline; a saturated block keeps at least one channel bright).
    tint : numpy.ndarray
        ``float32`` HxW: ``(largest - smallest) / largest`` channel ratio (0 when the pixel is the
        table's colour, only lighter or darker).
    """

    table: np.ndarray
    brightness: np.ndarray
    tint: np.ndarray


def _design(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    return np.stack([np.ones_like(u), u, v, u * u, u * v, v * v], axis=-1)


def _grid(h: int, w: int) -> tuple[np.ndarray, np.ndarray]:
    """Normalised coordinates (-0.5..0.5) of the cell centres of an h x w raster."""
    v, u = np.mgrid[0:h, 0:w].astype(np.float64)
    return (u + 0.5) / w - 0.5, (v + 0.5) / h - 0.5


@functools.lru_cache(maxsize=8)
def _design_matrix(h: int, w: int) -> np.ndarray:
    """The (h * w) x 6 design of :func:`_robust_fit`, kept per raster size (every image of a camera shares it)."""
    a = _design(*_grid(h, w)).reshape(-1, 6)
    a.setflags(write=False)
    return a


@functools.lru_cache(maxsize=8)
def _design_transposed(h: int, w: int) -> np.ndarray:
    """:func:`_design_matrix` transposed, contiguous (weighting its columns is then one fast pass)."""
    at = np.ascontiguousarray(_design_matrix(h, w).T)
    at.setflags(write=False)
    return at


def _robust_fit(samples: np.ndarray) -> np.ndarray:
    """Coefficients (6 x 3) of a quadratic surface per channel fitted robustly to ``samples`` (h x w x 3)."""
    h, w = samples.shape[:2]
    a = _design_matrix(h, w)
    at = _design_transposed(h, w)
    y = samples.reshape(-1, 3).astype(np.float64)
    ay = np.concatenate([a, y], axis=1)
    keep = np.ones(len(y), dtype=bool)
    coef = np.zeros((6, 3))
    for _ in range(4):
        # Normal equations over the kept samples, as 0 / 1 weights (no copy of the kept rows), both sides
        # from one product: a 6 x 6 solve (OpenCV's Cholesky: numpy's solve costs more in checks than in work).
        normal = (at * keep) @ ay
        _, coef = cv2.solve(normal[:, :6] + _RIDGE_6, normal[:, 6:], flags=cv2.DECOMP_CHOLESKY)
        fit = a @ coef
        # Residual relative to the fitted colour, worst channel.
        rel = np.abs(y - fit) / (np.abs(fit) + OFFSET)
        r = np.maximum(np.maximum(rel[:, 0], rel[:, 1]), rel[:, 2])  # column-wise: far faster than axis=1
        rk = r[keep]
        # The median by selection (what np.median does, without its copy-and-checks overhead).
        mid = len(rk) // 2
        part = np.partition(rk, [mid - 1, mid] if len(rk) % 2 == 0 else [mid])
        med = float(part[mid]) if len(rk) % 2 else 0.5 * float(part[mid - 1] + part[mid])
        new = r <= max(3.0 * 1.4826 * med, 0.04)
        if np.count_nonzero(new) < 12 or np.array_equal(new, keep):
            break
        keep = new
    return np.asarray(coef)


def _axes(h: int, w: int) -> tuple[np.ndarray, np.ndarray]:
    """Normalised column and row coordinates (-0.5..0.5) of the cell centres of an h x w raster."""
    return (np.arange(w) + 0.5) / w - 0.5, (np.arange(h) + 0.5) / h - 0.5


def _surface(coef: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Quadratic surfaces ``coef`` (6 x 3) on columns ``u`` x rows ``v``: ``float32`` len(v) x len(u) x 3.

    The surface is separable but for the ``u * v`` term, so it is built from a row and a column
    part by broadcasting instead of a full design matrix.
    """
    c = coef.astype(np.float32)
    uu = u.astype(np.float32)[None, :, None]
    vv = v.astype(np.float32)[:, None, None]
    col = c[0] + uu * (c[1] + uu * c[3])  # 1 x W x 3
    row = vv * (c[2] + vv * c[5])  # H x 1 x 3
    out: np.ndarray = col + row + (vv * c[4]) * uu
    return out


def check_background(image: np.ndarray, background: np.ndarray) -> None:
    """Refuse an empty-table image whose size is not the image's (naming both sizes)."""
    if background.shape != image.shape:
        h, w = image.shape[:2]
        raise ImageDecodeError(
            f"the empty-table image is {background.shape[1]} x {background.shape[0]} pixels but this image "
            f"is {w} x {h}; take both with the same camera"
        )


class TableModel:
    """The table's colour at every pixel of one image (see the module docstring).

    Parameters
    ----------
    image : numpy.ndarray
        HxWx3 ``uint8`` BGR.
    background : numpy.ndarray, optional
        The cell's empty-table image, same size as ``image``.
    """

    def __init__(self, image: np.ndarray, background: np.ndarray | None = None) -> None:
        h, w = image.shape[:2]
        self.shape = (h, w)
        sh, sw = max(h // _STEP, 2), max(w // _STEP, 2)
        small = cv2.resize(image, (sw, sh), interpolation=cv2.INTER_AREA).astype(np.float32)
        self._ref: np.ndarray | None = None
        if background is None:
            self._coef = _robust_fit(small)
            self._low = _surface(self._coef, *_axes(sh, sw))
            # The ratio's denominator on the fit's raster; interpolating it gives the interpolated
            # table + OFFSET wherever the table is not black (the floor only matters at 0).
            self._low8 = cv2.add(cv2.max(self._low, 0.0), _OFFSET3)
            return
        check_background(image, background)
        ref = np.asarray(cv2.GaussianBlur(background, (0, 0), 1.0), dtype=np.float32)
        ref_small = cv2.resize(ref, (sw, sh), interpolation=cv2.INTER_AREA)
        self._ref = ref
        self._coef = _robust_fit((small + OFFSET) / (ref_small + OFFSET))
        self._low = _surface(self._coef, *_axes(sh, sw))

    def window(self, y0: int, y1: int, x0: int, x1: int, *, offset: bool = False) -> np.ndarray:
        """The table colour in rows ``y0:y1`` and columns ``x0:x1`` of the image, ``float32`` BGR.

        The same values as that part of :meth:`image` (the smooth field interpolated bilinearly
        from the fit's raster), computed for the window alone. With ``offset`` the values are
        ``max(table, 0) + OFFSET``, the denominator of the ratio of a pixel to its table colour.
        """
        h, w = self.shape
        sh, sw = self._low.shape[:2]
        fx, fy = sw / w, sh / h
        # Window pixel (x, y) reads the fit's raster where cv2.resize would: (X + 0.5) * f - 0.5.
        m = np.array([[fx, 0.0, (x0 + 0.5) * fx - 0.5], [0.0, fy, (y0 + 0.5) * fy - 0.5]])
        smooth = cv2.warpAffine(
            self._low8 if offset and self._ref is None else self._low,
            m,
            (x1 - x0, y1 - y0),
            flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
            borderMode=cv2.BORDER_REPLICATE,
        )
        if self._ref is None:
            return np.asarray(smooth, dtype=np.float32)
        if offset:
            # (ref + OFFSET) * smooth is the table + OFFSET; the floor is OFFSET (a table colour of 0).
            floored: np.ndarray = cv2.max(cv2.multiply(self._ref[y0:y1, x0:x1] + np.float32(OFFSET), smooth), _OFFSET3)
            return floored
        out: np.ndarray = (self._ref[y0:y1, x0:x1] + np.float32(OFFSET)) * smooth - np.float32(OFFSET)
        return out

    def reduced(self, factor: int) -> np.ndarray:
        """The table colour on the ``factor`` times coarser raster that ``cv2.resize(..., INTER_AREA)`` makes."""
        h, w = self.shape
        size = (max(w // factor, 1), max(h // factor, 1))
        smooth = np.asarray(cv2.resize(self._low, size, interpolation=cv2.INTER_LINEAR), dtype=np.float32)
        if self._ref is None:
            return smooth
        ref = cv2.resize(self._ref, size, interpolation=cv2.INTER_AREA)
        out: np.ndarray = (ref + np.float32(OFFSET)) * smooth - np.float32(OFFSET)
        return out

    def image(self) -> np.ndarray:
        """The table colour at every pixel, ``float32`` HxWx3 BGR."""
        h, w = self.shape
        full = np.asarray(cv2.resize(self._low, (w, h), interpolation=cv2.INTER_LINEAR), dtype=np.float32)
        if self._ref is None:
            return full
        return np.asarray((self._ref + OFFSET) * full - OFFSET, dtype=np.float32)


def table_model(image: np.ndarray, background: np.ndarray | None = None) -> np.ndarray:
    """The table's colour at every pixel of ``image`` (``float32`` HxWx3 BGR); see :class:`TableModel`."""
    return TableModel(image, background).image()


def compare(image: np.ndarray, table: np.ndarray) -> TableView:
    """Split each pixel's difference from the table into brightness and tint (see the module docstring)."""
    num = cv2.add(image.astype(np.float32), OFFSET)
    den = cv2.add(cv2.max(table, 0.0), OFFSET)
    b, g, r = cv2.split(cv2.divide(num, den))
    hi = cv2.max(cv2.max(b, g), r)
    lo = cv2.min(cv2.min(b, g), r)
    tint = cv2.divide(cv2.subtract(hi, lo), cv2.max(hi, 1e-3))
    return TableView(table, np.asarray(hi, np.float32), np.asarray(tint, np.float32))


def tint_of(pixels: np.ndarray, table: np.ndarray) -> np.ndarray:
    """:attr:`TableView.tint` for ``(N, 3)`` pixels and their ``(N, 3)`` table colours."""
    ratio = (pixels.astype(np.float32) + OFFSET) / (np.maximum(table, 0.0) + OFFSET)
    b, g, r = ratio[:, 0], ratio[:, 1], ratio[:, 2]
    hi = np.maximum(np.maximum(b, g), r)
    out: np.ndarray = (hi - np.minimum(np.minimum(b, g), r)) / np.maximum(hi, 1e-3)
    return out
