"""Reading and writing camera images with explicit checks before any decoding.

Arrays are HxWx3 ``uint8`` in OpenCV's **BGR** channel order. Grey images are rejected: detection
tells block types apart by colour. Encoded input must be PNG or JPEG; its dimensions are read from
the header and checked against :class:`ImageLimits` before the pixels are decoded, so an oversized
file costs no memory, and a file whose structure ends early (no PNG ``IEND`` chunk, no JPEG
end-of-image marker) is reported as truncated rather than decoded into a partly grey picture.

Decided for what a picture *means*, as a viewer would show it:

- **Transparency** (HxWx4 BGRA arrays, PNGs with an alpha channel or a ``tRNS`` chunk) is composited onto
  white: a transparent pixel is "nothing there", and white is never foreground for the detector (neither
  dark nor coloured), whereas the black of the colour channels behind a transparent area would read as one
  large dark object.
- **EXIF orientation** (a JPEG's ``APP1`` Exif segment, a PNG's ``eXIf`` chunk) is applied, so a photo a
  phone stored sideways is seen upright, as every viewer shows it.
- A PNG is decoded from its pixel chunks only (``IHDR``, ``PLTE``, ``tRNS``, ``IDAT``, ``IEND``): text,
  colour-profile and other metadata chunks mean nothing to detection and are where the decoder's warnings
  come from, so they are left out, and a PNG of more than :data:`MAX_PNG_CHUNKS` chunks is refused before
  any decoding (a few kilobytes of empty text chunks would otherwise write megabytes of warnings).
"""

from __future__ import annotations

import struct
import zlib
from dataclasses import dataclass
from typing import Literal

import cv2
import numpy as np

from service.perception.errors import ImageDecodeError, ImageTooLargeError

__all__ = ["DEFAULT_LIMITS", "MAX_PNG_CHUNKS", "ImageLimits", "encode_image", "load_image"]

#: Most chunks a PNG may have; real encoders write a few metadata chunks and IDAT chunks of 8-64 KB, so even
#: a 20 MB image stays far below.
MAX_PNG_CHUNKS = 10_000
#: The chunks that make a PNG's pixels; the rest (text, profiles, times, ...) is left out before decoding.
_PNG_PIXEL_CHUNKS = frozenset({b"IHDR", b"PLTE", b"tRNS", b"IDAT", b"IEND"})
_EXIF_HEADER = b"Exif\x00\x00"
_ORIENTATION_TAG = 0x0112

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


def _exif_orientation(tiff: bytes) -> int:
    """The Orientation (1-8) of EXIF data in TIFF layout; 1 (as stored) when absent or unreadable."""
    if len(tiff) < 8:
        return 1
    if tiff.startswith(b"II*\x00"):
        order = "<"
    elif tiff.startswith(b"MM\x00*"):
        order = ">"
    else:
        return 1
    (ifd,) = struct.unpack(order + "I", tiff[4:8])
    if ifd + 2 > len(tiff):
        return 1
    (count,) = struct.unpack(order + "H", tiff[ifd : ifd + 2])
    for k in range(min(count, 512)):
        entry = tiff[ifd + 2 + 12 * k : ifd + 14 + 12 * k]
        if len(entry) < 12:
            return 1
        tag, kind, n = struct.unpack(order + "HHI", entry[:8])
        if tag == _ORIENTATION_TAG:
            if kind != 3 or n != 1:  # one SHORT, by the standard
                return 1
            (value,) = struct.unpack(order + "H", entry[8:10])
            return value if 1 <= value <= 8 else 1
    return 1


@dataclass(frozen=True)
class _Header:
    width: int
    height: int
    #: EXIF orientation, 1 when none
    orientation: int = 1
    #: the bytes the decoder gets (for a PNG, its pixel chunks only)
    data: bytes = b""


def _png_header(data: bytes) -> _Header:
    """Walk the chunk list: (width, height) from IHDR after checking that IEND is reached, the EXIF orientation
    of an ``eXIf`` chunk, and the file rebuilt from its pixel chunks."""
    pos = len(_PNG_SIGNATURE)
    size: tuple[int, int] | None = None
    orientation = 1
    kept = [_PNG_SIGNATURE]
    chunks = 0
    while True:
        if pos + 8 > len(data):
            raise ImageDecodeError("truncated PNG: the file ends before its IEND chunk")
        chunks += 1
        if chunks > MAX_PNG_CHUNKS:
            raise ImageDecodeError(
                f"PNG has more than {MAX_PNG_CHUNKS} chunks (images have a few): refused before decoding"
            )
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
        if ctype in _PNG_PIXEL_CHUNKS:
            kept.append(data[pos:end])
        elif ctype == b"eXIf":
            orientation = _exif_orientation(body[4:])
        if ctype == b"IEND":
            return _Header(int(size[0]), int(size[1]), orientation, b"".join(kept))
        pos = end


def _jpeg_header(data: bytes) -> _Header:
    """Find the frame header: (width, height) after checking for the end-of-image marker, and the orientation
    of an Exif segment before it."""
    if not data.rstrip(b"\x00\r\n ").endswith(b"\xff\xd9"):
        raise ImageDecodeError("truncated JPEG: no end-of-image marker")
    pos = 2
    orientation = 1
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
            return _Header(int(width), int(height), orientation, data)
        if marker == 0xE1 and data[pos + 4 : pos + 10] == _EXIF_HEADER:
            orientation = _exif_orientation(data[pos + 10 : pos + 2 + length])
        if marker == 0xDA:  # start of scan before any frame header
            break
        pos += 2 + length
    raise ImageDecodeError("corrupt JPEG: no frame header with the image size")


def _oriented(a: np.ndarray, orientation: int) -> np.ndarray:
    """The pixels as shown: EXIF orientation 2-8 mirrors and/or turns the stored picture."""
    if orientation == 2:
        return a[:, ::-1]
    if orientation == 3:
        return a[::-1, ::-1]
    if orientation == 4:
        return a[::-1]
    if orientation == 5:
        return a.swapaxes(0, 1)
    if orientation == 6:  # stored turned a quarter anticlockwise: turn it clockwise
        return np.rot90(a, -1)
    if orientation == 7:
        return a[::-1, ::-1].swapaxes(0, 1)
    if orientation == 8:
        return np.rot90(a, 1)
    return a


def _on_white(bgr: np.ndarray, alpha: np.ndarray) -> np.ndarray:
    """Composite a BGR image with its alpha (uint8) onto white."""
    a = alpha.astype(np.uint16)[:, :, None]
    out: np.ndarray = (bgr.astype(np.uint16) * a + 255 * (255 - a) + 127) // 255
    return out.astype(np.uint8)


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
        a = _on_white(a[:, :, :3], a[:, :, 3]) if bool((a[:, :, 3] != 255).any()) else a[:, :, :3]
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
        header = _png_header(data)
    elif data.startswith(_JPEG_SOI):
        header = _jpeg_header(data)
    else:
        raise ImageDecodeError("not an image: the data is neither PNG nor JPEG")
    width, height = header.width, header.height
    _check_dims(width, height, limits)
    # IMREAD_UNCHANGED keeps the alpha channel (composited by _from_array) and applies no orientation itself.
    decoded = cv2.imdecode(np.frombuffer(header.data, dtype=np.uint8), cv2.IMREAD_UNCHANGED)
    if decoded is None:
        raise ImageDecodeError("corrupt image: the decoder could not read the pixel data")
    if decoded.shape[:2] != (height, width):
        raise ImageDecodeError(
            f"corrupt image: header says {width} x {height}, decoded {decoded.shape[1]} x {decoded.shape[0]}"
        )
    return _from_array(_oriented(decoded, header.orientation))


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
