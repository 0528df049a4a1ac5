import struct
import zlib

import numpy as np
import pytest

from service.perception import (
    ImageDecodeError,
    ImageLimits,
    ImageTooLargeError,
    detect,
    encode_image,
    load_image,
    render_image,
)


@pytest.fixture(scope="module")
def picture() -> np.ndarray:
    return render_image([("cube", 100, 100, 10)], 160, 120, seed=1)


def test_png_and_jpeg_round_trip(picture: np.ndarray) -> None:
    png = encode_image(picture, "png")
    assert png.startswith(b"\x89PNG")
    assert np.array_equal(load_image(png), picture)
    jpg = encode_image(picture, "jpeg", 90)
    back = load_image(jpg)
    assert back.shape == picture.shape
    assert float(np.abs(back.astype(int) - picture.astype(int)).mean()) < 4.0


def test_bgra_array_drops_alpha(picture: np.ndarray) -> None:
    bgra = np.dstack([picture, np.full(picture.shape[:2], 255, np.uint8)])
    assert np.array_equal(load_image(bgra), picture)


def _png_header_only(width: int, height: int) -> bytes:
    ihdr = struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0)
    chunk = struct.pack(">I", len(ihdr)) + b"IHDR" + ihdr + struct.pack(">I", zlib.crc32(b"IHDR" + ihdr))
    iend = struct.pack(">I", 0) + b"IEND" + struct.pack(">I", zlib.crc32(b"IEND"))
    return b"\x89PNG\r\n\x1a\n" + chunk + iend


@pytest.mark.parametrize(
    ("data", "error", "fragment"),
    [
        (b"", ImageDecodeError, "zero bytes"),
        (b"hello world, not a picture", ImageDecodeError, "neither PNG nor JPEG"),
        (b"GIF89a" + b"\x00" * 20, ImageDecodeError, "neither PNG nor JPEG"),
        ("a string", ImageDecodeError, "got str"),
        (12345, ImageDecodeError, "got int"),
        (np.zeros((0, 10, 3), np.uint8), ImageDecodeError, "zero-size"),
        (np.zeros((10, 10), np.uint8), ImageDecodeError, "grey image"),
        (np.zeros((10, 10, 1), np.uint8), ImageDecodeError, "grey image"),
        (np.zeros((10, 10, 2), np.uint8), ImageDecodeError, "HxWx3"),
        (np.zeros((10, 10, 3), np.float32), ImageDecodeError, "dtype uint8"),
        (np.zeros((4100, 8, 3), np.uint8), ImageTooLargeError, "over the limit of 4096 x 4096"),
        (_png_header_only(5000, 10), ImageTooLargeError, "5000 x 10"),
        (_png_header_only(0, 10), ImageDecodeError, "zero-size"),
    ],
)
def test_bad_images_are_named(data: object, error: type[Exception], fragment: str) -> None:
    with pytest.raises(error) as exc:
        load_image(data)  # type: ignore[arg-type]
    assert fragment in str(exc.value)
    with pytest.raises(error):
        detect(data)  # type: ignore[arg-type]


def test_truncated_files_are_reported(picture: np.ndarray) -> None:
    png = encode_image(picture, "png")
    jpg = encode_image(picture, "jpeg", 85)
    with pytest.raises(ImageDecodeError, match="truncated PNG"):
        load_image(png[: len(png) // 2])
    with pytest.raises(ImageDecodeError, match="truncated PNG"):
        load_image(png[:20])
    with pytest.raises(ImageDecodeError, match="truncated JPEG"):
        load_image(jpg[: len(jpg) // 2])
    corrupt = bytearray(png)
    corrupt[40] ^= 0xFF
    with pytest.raises(ImageDecodeError, match="checksum"):
        load_image(bytes(corrupt))


def test_byte_and_pixel_limits(picture: np.ndarray) -> None:
    png = encode_image(picture, "png")
    with pytest.raises(ImageTooLargeError, match="bytes, over the limit"):
        load_image(png, ImageLimits(max_bytes=len(png) - 1))
    with pytest.raises(ImageTooLargeError, match="160 x 120"):
        load_image(png, ImageLimits(max_width=100))
    with pytest.raises(ImageTooLargeError):
        detect(png, limits=ImageLimits(max_height=64))
    assert load_image(png, ImageLimits(max_bytes=len(png))).shape == (120, 160, 3)


def test_grey_png_is_rejected(picture: np.ndarray) -> None:
    import cv2

    ok, buf = cv2.imencode(".png", cv2.cvtColor(picture, cv2.COLOR_BGR2GRAY))
    assert ok
    with pytest.raises(ImageDecodeError, match="grey image"):
        load_image(buf.tobytes())


def test_bad_encode_arguments(picture: np.ndarray) -> None:
    with pytest.raises(ImageDecodeError, match="unknown image format"):
        encode_image(picture, "gif")  # type: ignore[arg-type]
    with pytest.raises(ImageDecodeError, match="quality"):
        encode_image(picture, "jpeg", 0)


@pytest.mark.parametrize("fmt", ["PNG", "JPEG"])
@pytest.mark.parametrize("orientation", range(1, 9))
def test_exif_orientation_is_applied_as_viewers_do(fmt: str, orientation: int) -> None:
    import io

    from PIL import Image, ImageOps

    rgb = np.random.default_rng(orientation).integers(0, 255, (5, 7, 3), dtype=np.uint8)
    im = Image.fromarray(rgb)
    exif = im.getexif()
    exif[0x0112] = orientation
    out = io.BytesIO()
    im.save(out, fmt, exif=exif.tobytes(), **({"quality": 100, "subsampling": 0} if fmt == "JPEG" else {}))
    shown = np.asarray(ImageOps.exif_transpose(Image.open(io.BytesIO(out.getvalue()))).convert("RGB"))[:, :, ::-1]
    got = load_image(out.getvalue())
    assert got.shape == shown.shape
    assert int(np.abs(got.astype(int) - shown.astype(int)).max()) <= (0 if fmt == "PNG" else 8)


def test_transparency_is_composited_onto_white() -> None:
    import cv2

    bgra = np.zeros((2, 2, 4), np.uint8)
    bgra[0, 0] = (10, 20, 30, 255)  # opaque
    bgra[1, 1] = (0, 0, 200, 128)  # half transparent red over white
    ok, png = cv2.imencode(".png", bgra)
    assert ok
    for image in (png.tobytes(), bgra):
        got = load_image(image)
        assert got[0, 0].tolist() == [10, 20, 30]
        assert got[0, 1].tolist() == [255, 255, 255] and got[1, 0].tolist() == [255, 255, 255]
        assert got[1, 1].tolist() == [127, 127, 227]
