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

from dataclasses import dataclass

import cv2
import numpy as np

from service.perception.errors import ImageDecodeError

__all__ = ["TableView", "compare", "table_model"]

_STEP = 8  # downsampling of the fit
_OFFSET = 8.0  # added to pixel and table before dividing: dark pixels do not blow up the ratio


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


def _design(h: int, w: int) -> np.ndarray:
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    u = (xx + 0.5) / w - 0.5
    v = (yy + 0.5) / h - 0.5
    return np.stack([np.ones_like(u), u, v, u * u, u * v, v * v], axis=-1).reshape(-1, 6)


def _robust_fit(samples: np.ndarray, h: int, w: int) -> np.ndarray:
    """Fit a quadratic surface per channel to ``samples`` (h x w x 3); return its values (h x w x 3)."""
    a = _design(h, w)
    y = samples.reshape(-1, 3).astype(np.float64)
    keep = np.ones(len(y), dtype=bool)
    fit = np.empty_like(y)
    for _ in range(4):
        coef, *_ = np.linalg.lstsq(a[keep], y[keep], rcond=None)
        fit = a @ coef
        # Residual relative to the fitted colour, worst channel.
        r = np.max(np.abs(y - fit) / (np.abs(fit) + _OFFSET), axis=1)
        med = float(np.median(r[keep]))
        new = r <= max(3.0 * 1.4826 * med, 0.04)
        if new.sum() < 12 or np.array_equal(new, keep):
            break
        keep = new
    out: np.ndarray = fit.reshape(h, w, 3).astype(np.float32)
    return out


def table_model(image: np.ndarray, background: np.ndarray | None = None) -> np.ndarray:
    """The table's colour at every pixel of ``image`` (``float32`` HxWx3 BGR).

    Parameters
    ----------
    image : numpy.ndarray
        HxWx3 ``uint8`` BGR.
    background : numpy.ndarray, optional
        The cell's empty-table image, same size as ``image``.
    """
    h, w = image.shape[:2]
    sh, sw = max(h // _STEP, 2), max(w // _STEP, 2)
    small = cv2.resize(image, (sw, sh), interpolation=cv2.INTER_AREA).astype(np.float32)
    if background is None:
        fit = _robust_fit(small, sh, sw)
        return np.asarray(cv2.resize(fit, (w, h), interpolation=cv2.INTER_LINEAR), dtype=np.float32)
    if background.shape != image.shape:
        raise ImageDecodeError(
            f"the empty-table image is {background.shape[1]} x {background.shape[0]} pixels but this image is "
            f"{w} x {h}; take both with the same camera"
        )
    ref = np.asarray(cv2.GaussianBlur(background.astype(np.float32), (0, 0), 1.0), dtype=np.float32)
    ref_small = cv2.resize(ref, (sw, sh), interpolation=cv2.INTER_AREA)
    gain = _robust_fit((small + _OFFSET) / (ref_small + _OFFSET), sh, sw)
    full = cv2.resize(gain, (w, h), interpolation=cv2.INTER_LINEAR)
    return np.asarray((ref + _OFFSET) * full - _OFFSET, dtype=np.float32)


def compare(image: np.ndarray, table: np.ndarray) -> TableView:
    """Split each pixel's difference from the table into brightness and tint (see the module docstring)."""
    num = cv2.add(image.astype(np.float32), _OFFSET)
    den = cv2.add(cv2.max(table, 0.0), _OFFSET)
    b, g, r = cv2.split(cv2.divide(num, den))
    hi = cv2.max(cv2.max(b, g), r)
    lo = cv2.min(cv2.min(b, g), r)
    tint = cv2.divide(cv2.subtract(hi, lo), cv2.max(hi, 1e-3))
    return TableView(table, np.asarray(hi, np.float32), np.asarray(tint, np.float32))
