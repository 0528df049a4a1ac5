"""Reading and writing camera images with explicit checks before any decoding.

Arrays are HxWx3 ``uint8`` in OpenCV's **BGR** channel order (HxWx4 BGRA has its alpha dropped).
Grey images are rejected: detection tells block types apart by colour. Encoded input must be
PNG or JPEG; its dimensions are read from the header and checked against :class:`ImageLimits`
before the pixels are decoded, so an oversized file costs no memory, and a file whose structure
ends early (no PNG ``IEND`` chunk, no JPEG end-of-image marker) is reported as truncated rather
than decoded into a partly grey picture.
"""

from __future__ import annotations

import struct
import zlib
from dataclasses import dataclass
from typing import Literal

import cv2
import numpy as np

from service.perception.errors import ImageDecodeError, ImageTooLargeError

__all__ = ["DEFAULT_LIMITS", "ImageLimits", "encode_image", "load_image"]

_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
_JPEG_SOI = b"\xff\xd8\xff"
# Start-of-frame markers carry the dimensions; C4 (DHT), C8 (JPG) and CC (DAC) share the range.
_JPEG_SOF = {0xC0, 0xC1, 0xC2, 0xC3, 0xC5, 0xC6, 0xC7, 0xC9, 0xCA, 0xCB, 0xCD, 0xCE, 0xCF}


@dataclass(frozen=True)
class ImageLimits:
    """Largest accepted image: pixel dimensions, pixel count (None: only the dimensions) and encoded size."""

    max_width: int = 4096
    max_height: int = 4096
    max_bytes: int = 20 * 1024 * 1024
    max_pixels: int | None = None


DEFAULT_LIMITS = ImageLimits()


def _check_dims(width: int, height: int, limits: ImageLimits) -> None:
    if width <= 0 or height <= 0:
        raise ImageDecodeError(f"zero-size image ({width} x {height} pixels)")
    if width > limits.max_width or height > limits.max_height:
        raise ImageTooLargeError(
            f"image is {width} x {height} pixels, over the limit of {limits.max_width} x {limits.max_height}"
        )
    if limits.max_pixels is not None and width * height > limits.max_pixels:
        raise ImageTooLargeError(
            f"image is {width} x {height} = {width * height} pixels, over the limit of {limits.max_pixels}"
        )


def _png_size(data: bytes) -> tuple[int, int]:
    """Walk the chunk list; return (width, height) from IHDR after checking that IEND is reached."""
    pos = len(_PNG_SIGNATURE)
    size: tuple[int, int] | None = None
    while True:
        if pos + 8 > len(data):
            raise ImageDecodeError("truncated PNG: the file ends before its IEND chunk")
        length, ctype = struct.unpack(">I4s", data[pos : pos + 8])
        end = pos + 8 + length + 4
        if end > len(data):
            raise ImageDecodeError(f"truncated PNG: chunk {ctype.decode('latin-1')!r} runs past the end of the file")
        body = data[pos + 4 : pos + 8 + length]
        (crc,) = struct.unpack(">I", data[end - 4 : end])
        if zlib.crc32(body) & 0xFFFFFFFF != crc:
            raise ImageDecodeError(f"corrupt PNG: checksum mismatch in chunk {ctype.decode('latin-1')!r}")
        if size is None:
            if ctype != b"IHDR" or length < 8:
                raise ImageDecodeError("corrupt PNG: the first chunk is not IHDR")
            size = struct.unpack(">II", data[pos + 8 : pos + 16])
        if ctype == b"IEND":
            return size
        pos = end


def _jpeg_size(data: bytes) -> tuple[int, int]:
    """Find the frame header; return (width, height) after checking for the end-of-image marker."""
    if not data.rstrip(b"\x00\r\n ").endswith(b"\xff\xd9"):
        raise ImageDecodeError("truncated JPEG: no end-of-image marker")
    pos = 2
    while pos + 4 <= len(data):
        if data[pos] != 0xFF:
            raise ImageDecodeError("corrupt JPEG: bad marker structure in the header")
        marker = data[pos + 1]
        if marker == 0xFF:  # fill byte
            pos += 1
            continue
        if marker in (0xD8, 0x01) or 0xD0 <= marker <= 0xD7:
            pos += 2
            continue
        (length,) = struct.unpack(">H", data[pos + 2 : pos + 4])
        if marker in _JPEG_SOF:
            if pos + 9 > len(data):
                break
            height, width = struct.unpack(">HH", data[pos + 5 : pos + 9])
            return int(width), int(height)
        if marker == 0xDA:  # start of scan before any frame header
            break
        pos += 2 + length
    raise ImageDecodeError("corrupt JPEG: no frame header with the image size")


def _from_array(a: np.ndarray) -> np.ndarray:
    if a.size == 0:
        raise ImageDecodeError(f"zero-size image array (shape {a.shape})")
    if a.ndim == 2 or (a.ndim == 3 and a.shape[2] == 1):
        raise ImageDecodeError(
            f"grey image (shape {a.shape}): detection needs a colour image, HxWx3 uint8 in BGR order"
        )
    if a.ndim != 3 or a.shape[2] not in (3, 4):
        raise ImageDecodeError(f"image array must be HxWx3 (BGR) or HxWx4 (BGRA), got shape {a.shape}")
    if a.dtype == np.uint16:
        a = (a >> 8).astype(np.uint8)
    elif a.dtype != np.uint8:
        raise ImageDecodeError(f"image array must have dtype uint8, got {a.dtype}")
    if a.shape[2] == 4:
        a = a[:, :, :3]
    return np.ascontiguousarray(a)


def load_image(image: bytes | bytearray | memoryview | np.ndarray, limits: ImageLimits = DEFAULT_LIMITS) -> np.ndarray:
    """Validate and decode an image into an HxWx3 ``uint8`` BGR array.

    Parameters
    ----------
    image : bytes or numpy.ndarray
        PNG or JPEG bytes, or an HxWx3 (BGR) / HxWx4 (BGRA) ``uint8`` array.
    limits : ImageLimits
        Size limits checked before decoding.

    Raises
    ------
    ImageDecodeError
        Not PNG/JPEG, truncated, corrupt, zero-size, grey, or a wrong array layout.
    ImageTooLargeError
        Over the pixel or byte limit.
    """
    if isinstance(image, np.ndarray):
        a = _from_array(image)
        _check_dims(a.shape[1], a.shape[0], limits)
        return a
    if not isinstance(image, (bytes, bytearray, memoryview)):
        raise ImageDecodeError(f"not an image: expected PNG/JPEG bytes or a uint8 array, got {type(image).__name__}")
    data = bytes(image)
    if not data:
        raise ImageDecodeError("not an image: zero bytes")
    if len(data) > limits.max_bytes:
        raise ImageTooLargeError(f"encoded image is {len(data)} bytes, over the limit of {limits.max_bytes}")
    if data.startswith(_PNG_SIGNATURE):
        width, height = _png_size(data)
    elif data.startswith(_JPEG_SOI):
        width, height = _jpeg_size(data)
    else:
        raise ImageDecodeError("not an image: the data is neither PNG nor JPEG")
    _check_dims(width, height, limits)
    decoded = cv2.imdecode(np.frombuffer(data, dtype=np.uint8), cv2.IMREAD_UNCHANGED)
    if decoded is None:
        raise ImageDecodeError("corrupt image: the decoder could not read the pixel data")
    if decoded.shape[:2] != (height, width):
        raise ImageDecodeError(
            f"corrupt image: header says {width} x {height}, decoded {decoded.shape[1]} x {decoded.shape[0]}"
        )
    return _from_array(decoded)


def encode_image(image: np.ndarray, format: Literal["png", "jpeg"] = "png", quality: int = 90) -> bytes:
    """Encode an HxWx3 ``uint8`` BGR array as PNG or JPEG bytes (``quality`` 1-100 for JPEG)."""
    a = _from_array(np.asarray(image))
    if format == "png":
        ok, buf = cv2.imencode(".png", a)
    elif format == "jpeg":
        if not 1 <= int(quality) <= 100:
            raise ImageDecodeError(f"JPEG quality must be 1-100, got {quality!r}")
        ok, buf = cv2.imencode(".jpg", a, [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    else:
        raise ImageDecodeError(f"unknown image format {format!r}; use 'png' or 'jpeg'")
    if not ok:
        raise ImageDecodeError(f"could not encode the image as {format}")
    return bytes(buf.tobytes())
