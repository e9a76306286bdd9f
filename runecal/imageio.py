"""The one checked image reader: header size first, a pixel limit, then OpenCV's decoder.

Every image runecal reads goes through :func:`read_image`. Before anything is decoded the
file's header is read in plain Python (PNG, JPEG, TIFF, BMP, PNM, WebP) for the width, height,
channels and bit depth; an image of more than ``max_pixels`` pixels is refused with its real
size and the limit in the message, so that a small compressed file describing a huge image (a
"decompression bomb": an 875 KB PNG of 30000 x 30000 pixels) costs no memory. Decoded, an
image takes ``width * height * channels * bytes per sample`` bytes (a 250 MP 8-bit grey image
250 MB; 16-bit RGBA 2 GB), and the detector's working copies a few times that.

OpenCV's codecs print their own complaints (``libpng error: ...``) on the process's stderr;
they are captured during the decode and, when the decode fails, their first line becomes part
of the one-line reason instead of appearing before it.

The limit is :data:`DEFAULT_MAX_PIXELS` unless changed with :func:`set_max_pixels` (the CLI's
``--max-pixels``; worker processes forked afterwards inherit it).
"""

from __future__ import annotations

import contextlib
import os
import struct
import tempfile
import threading
from dataclasses import dataclass
from typing import TYPE_CHECKING, Iterator

from .errors import ImageFileError

if TYPE_CHECKING:  # numpy is imported where an image is decoded (the CLI's parser stays light)
    import numpy as np

__all__ = ["DEFAULT_MAX_PIXELS", "MIN_SIDE", "ImageHeader", "read_header", "check_header", "read_image",
           "declared_response", "png_with_response",
           "set_max_pixels", "get_max_pixels", "add_max_pixels_argument", "MAX_PIXELS_HELP"]

#: Default pixel limit (250 MP: above every sensor in common use, 100-150 MP medium format;
#: far below what a bomb header claims).
DEFAULT_MAX_PIXELS = 250_000_000
#: Smallest accepted width and height, pixels (a tag needs tens of pixels; below this the
#: detectors have nothing to work on and some OpenCV routines assert).
MIN_SIDE = 8

_max_pixels = DEFAULT_MAX_PIXELS
_stderr_lock = threading.Lock()


def set_max_pixels(n: int | None) -> None:
    """Set the pixel limit of :func:`read_image` (None: the default).

    Raises
    ------
    ValueError
        If ``n`` is not a positive integer.
    """
    global _max_pixels
    if n is None:
        _max_pixels = DEFAULT_MAX_PIXELS
        return
    if isinstance(n, bool) or int(n) != n or int(n) < 1:
        raise ValueError(f"max_pixels must be a positive integer, got {n!r}")
    _max_pixels = int(n)


def get_max_pixels() -> int:
    """The pixel limit in force."""
    return _max_pixels


MAX_PIXELS_HELP = (f"refuse images of more pixels than this, read from the file's header before decoding "
                   f"(default {DEFAULT_MAX_PIXELS}; decoded 8-bit grey takes 1 byte per pixel, 16-bit RGBA 8)")


def _positive_int(text: str) -> int:
    import argparse

    try:
        v = int(float(text)) if "e" in text.lower() else int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a positive integer, got {text!r}") from None
    if v < 1:
        raise argparse.ArgumentTypeError(f"must be a positive integer, got {text!r}")
    return v


def add_max_pixels_argument(parser) -> None:
    """Add ``--max-pixels N`` to a command's parser (the command calls :func:`set_max_pixels`)."""
    parser.add_argument("--max-pixels", type=_positive_int, default=DEFAULT_MAX_PIXELS, metavar="N",
                        help=MAX_PIXELS_HELP)


@dataclass(frozen=True)
class ImageHeader:
    """What an image file's header says, read without decoding.

    Attributes
    ----------
    format : str
        ``png``, ``jpeg``, ``tiff``, ``bmp``, ``pnm`` or ``webp``.
    width, height : int, pixels
    channels : int
        Samples per pixel as decoded (palette PNGs: 3).
    bits : int
        Bits per sample.
    """

    format: str
    width: int
    height: int
    channels: int
    bits: int

    @property
    def pixels(self) -> int:
        return self.width * self.height

    @property
    def decoded_bytes(self) -> int:
        """Size of the decoded array, bytes."""
        return self.pixels * self.channels * max(1, (self.bits + 7) // 8)

    def describe(self) -> str:
        kind = {1: "grey", 2: "grey+alpha", 3: "RGB", 4: "RGBA"}.get(self.channels, f"{self.channels}-channel")
        return (f"{self.width} x {self.height} = {_count(self.pixels)} ({self.bits}-bit {kind} {self.format}, "
                f"{_gb(self.decoded_bytes)} decoded)")


def _gb(n: int) -> str:
    return f"{n / 1e9:.1f} GB" if n >= 1e9 else (f"{n / 1e6:.0f} MB" if n >= 1e6 else f"{n / 1e3:.0f} KB")


def _count(n: int) -> str:
    """A pixel count: ``900.0 MP`` or, below 1 MP, ``8000 pixels``."""
    return f"{n / 1e6:.1f} MP" if n >= 1e6 else f"{n} pixels"


def _png(f, head: bytes) -> ImageHeader:
    # 8-byte signature, then the IHDR chunk: length, "IHDR", width, height, bit depth, colour type
    if len(head) < 26 or head[12:16] != b"IHDR":
        raise ValueError("PNG without an IHDR chunk")
    w, h, bits, ctype = struct.unpack(">IIBB", head[16:26])
    channels = {0: 1, 2: 3, 3: 3, 4: 2, 6: 4}.get(ctype)
    if channels is None:
        raise ValueError(f"PNG colour type {ctype} is not defined")
    return ImageHeader("png", w, h, channels, 8 if ctype == 3 else bits)


def _jpeg(f) -> ImageHeader:
    # segments after SOI (FFD8): FF marker, 2-byte length; the SOFn segment (C0-CF except C4,
    # C8, CC) holds precision, height, width, components
    f.seek(2)
    for _ in range(10000):
        b = f.read(1)
        while b and b != b"\xff":
            b = f.read(1)
        while b == b"\xff":
            b = f.read(1)
        if not b:
            break
        m = b[0]
        if m in (0xD8, 0x01) or 0xD0 <= m <= 0xD7:
            continue
        if m in (0xD9, 0xDA):
            break
        raw = f.read(2)
        if len(raw) < 2:
            break
        n = struct.unpack(">H", raw)[0]
        if 0xC0 <= m <= 0xCF and m not in (0xC4, 0xC8, 0xCC):
            seg = f.read(6)
            if len(seg) < 6:
                break
            bits, h, w, comp = struct.unpack(">BHHB", seg)
            return ImageHeader("jpeg", w, h, comp, bits)
        f.seek(n - 2, os.SEEK_CUR)
    raise ValueError("JPEG without a frame header (SOF)")


def _tiff(f, head: bytes) -> ImageHeader:
    end = "<" if head[:2] == b"II" else ">"
    magic = struct.unpack(end + "H", head[2:4])[0]
    if magic == 43:  # BigTIFF: 8-byte offsets
        f.seek(8)
        off = struct.unpack(end + "Q", f.read(8))[0]
        f.seek(off)
        n = struct.unpack(end + "Q", f.read(8))[0]
        size, hdr = 20, end + "HHQ"
    else:
        off = struct.unpack(end + "I", head[4:8])[0]
        f.seek(off)
        n = struct.unpack(end + "H", f.read(2))[0]
        size, hdr = 12, end + "HHI"
    vals: dict[int, int] = {}
    for _ in range(min(n, 4096)):
        e = f.read(size)
        if len(e) < size:
            break
        tag, typ, count = struct.unpack(hdr, e[:struct.calcsize(hdr)])
        v = e[struct.calcsize(hdr):]
        if typ == 3:
            val = struct.unpack(end + "H", v[:2])[0]
        elif typ == 4:
            val = struct.unpack(end + "I", v[:4])[0]
        elif typ == 16:
            val = struct.unpack(end + "Q", v[:8])[0]
        else:
            continue
        if count == 1:
            vals[tag] = val
        elif tag == 258:  # BitsPerSample, one per sample: inline when they fit, else at an offset
            width = {3: 2, 4: 4, 16: 8}[typ]
            inline = 8 if magic == 43 else 4
            if count * width > inline:
                here = f.tell()
                f.seek(val)
                raw = f.read(width)
                f.seek(here)
                val = struct.unpack(end + {2: "H", 4: "I", 8: "Q"}[width], raw)[0] if len(raw) == width else 8
            vals[tag] = val
    if 256 not in vals or 257 not in vals:
        raise ValueError("TIFF without ImageWidth/ImageLength")
    return ImageHeader("tiff", vals[256], vals[257], vals.get(277, 1), vals.get(258, 1))


def _bmp(head: bytes) -> ImageHeader:
    dib = struct.unpack("<I", head[14:18])[0]
    if dib == 12:
        w, h, _, bpp = struct.unpack("<HHHH", head[18:26])
    else:
        w, h, _, bpp = struct.unpack("<iiHH", head[18:30])
    return ImageHeader("bmp", abs(w), abs(h), 4 if bpp == 32 else (3 if bpp > 8 else 1), 8)


def _pnm(f) -> ImageHeader:
    f.seek(0)
    data = f.read(1024)
    kind = data[:2]
    tokens: list[bytes] = []
    for line in data[2:].split(b"\n"):
        tokens += line.split(b"#", 1)[0].split()
        if len(tokens) >= 3:
            break
    need = 2 if kind in (b"P1", b"P4") else 3
    if len(tokens) < need:
        raise ValueError("PNM header is incomplete")
    w, h = int(tokens[0]), int(tokens[1])
    maxval = int(tokens[2]) if need == 3 else 1
    return ImageHeader("pnm", w, h, 3 if kind in (b"P3", b"P6") else 1, 16 if maxval > 255 else 8)


def _webp(head: bytes) -> ImageHeader:
    chunk = head[12:16]
    if chunk == b"VP8 " and len(head) >= 30:
        w, h = struct.unpack("<HH", head[26:30])
        return ImageHeader("webp", w & 0x3FFF, h & 0x3FFF, 3, 8)
    if chunk == b"VP8L" and len(head) >= 25:
        b = head[21:25]
        w = 1 + (((b[1] & 0x3F) << 8) | b[0])
        h = 1 + (((b[3] & 0xF) << 10) | (b[2] << 2) | ((b[1] & 0xC0) >> 6))
        return ImageHeader("webp", w, h, 4, 8)
    if chunk == b"VP8X" and len(head) >= 30:
        w = 1 + int.from_bytes(head[24:27], "little")
        h = 1 + int.from_bytes(head[27:30], "little")
        return ImageHeader("webp", w, h, 4, 8)
    raise ValueError("WebP without a VP8/VP8L/VP8X header")


def read_header(path: str | os.PathLike) -> ImageHeader | None:
    """The header of an image file, without decoding it.

    Returns
    -------
    ImageHeader, or None when the format is not one of PNG, JPEG, TIFF, BMP, PNM, WebP
    (OpenCV's own limits then apply).

    Raises
    ------
    ImageFileError
        If the file cannot be opened, or is one of those formats with a broken header.
    """
    try:
        with open(path, "rb") as f:
            head = f.read(64)
            try:
                if head[:8] == b"\x89PNG\r\n\x1a\n":
                    return _png(f, head)
                if head[:2] == b"\xff\xd8":
                    return _jpeg(f)
                if head[:4] in (b"II*\x00", b"MM\x00*", b"II+\x00", b"MM\x00+"):
                    return _tiff(f, head)
                if head[:2] == b"BM" and len(head) >= 30:
                    return _bmp(head)
                if len(head) >= 3 and head[:1] == b"P" and head[1:2] in b"123456" and head[2:3].isspace():
                    return _pnm(f)
                if head[:4] == b"RIFF" and head[8:12] == b"WEBP":
                    return _webp(head)
            except (ValueError, struct.error) as e:
                raise ImageFileError(f"{path}: broken image header ({e})") from None
    except FileNotFoundError:
        raise ImageFileError(f"image not found: {path}") from None
    except IsADirectoryError:
        raise ImageFileError(f"{path} is a folder, not an image") from None
    except OSError as e:
        raise ImageFileError(f"cannot read image {path}: {e.strerror or e}") from None
    return None


def check_header(path: str | os.PathLike, max_pixels: int | None = None) -> ImageHeader | None:
    """:func:`read_header`, and refuse an image above the pixel limit or below :data:`MIN_SIDE`.

    Raises
    ------
    ImageFileError
        Broken header, too large (the message gives the real size and the limit), too small.
    """
    limit = _max_pixels if max_pixels is None else int(max_pixels)
    h = read_header(path)
    if h is None:
        return None
    if h.pixels > limit:
        raise ImageFileError(f"{path}: image is {h.describe()}, above the limit of {_count(limit).replace('.0 MP', ' MP')} "
                             f"(--max-pixels {limit}); not decoded")
    if h.width < MIN_SIDE or h.height < MIN_SIDE:
        raise ImageFileError(f"{path}: image is {h.width} x {h.height} pixels, too small "
                             f"(at least {MIN_SIDE} x {MIN_SIDE})")
    return h


@contextlib.contextmanager
def _captured_stderr() -> Iterator[list[str]]:
    """Redirect file descriptor 2 (where C libraries print) for the duration; yields a list that
    receives the captured lines."""
    lines: list[str] = []
    with _stderr_lock:
        try:
            fd = os.dup(2)
        except OSError:  # no stderr at all
            yield lines
            return
        with tempfile.TemporaryFile() as tmp:
            try:
                os.dup2(tmp.fileno(), 2)
                yield lines
            finally:
                os.dup2(fd, 2)
                os.close(fd)
                tmp.seek(0)
                lines += [ln.strip() for ln in tmp.read(4096).decode("utf-8", "replace").splitlines() if ln.strip()]


def read_image(path: str | os.PathLike, flags: str = "unchanged", max_pixels: int | None = None) -> np.ndarray:
    """Read an image file, refusing it from its header when it is too large.

    Parameters
    ----------
    path : path-like
    flags : {"unchanged", "gray"}
        ``unchanged``: 8/16-bit, grey or colour as stored (EXIF orientation ignored);
        ``gray``: 8-bit grey.
    max_pixels : int, optional
        Pixel limit (default: :func:`get_max_pixels`).

    Returns
    -------
    (H, W) or (H, W, C) array, indexed ``[row, col]``.

    Raises
    ------
    ImageFileError
        Missing, empty, not an image, truncated or corrupt (with the codec's first complaint),
        above the pixel limit, or below :data:`MIN_SIDE`.
    """
    import cv2
    import numpy as np

    limit = _max_pixels if max_pixels is None else int(max_pixels)
    p = str(path)
    try:
        size = os.path.getsize(p)
    except FileNotFoundError:
        raise ImageFileError(f"image not found: {p}") from None
    except OSError as e:
        raise ImageFileError(f"cannot read image {p}: {e.strerror or e}") from None
    if size == 0:
        raise ImageFileError(f"{p}: empty file")
    check_header(p, limit)
    try:
        data = np.fromfile(p, np.uint8)
    except OSError as e:
        raise ImageFileError(f"cannot read image {p}: {e.strerror or e}") from None
    mode = (cv2.IMREAD_UNCHANGED | cv2.IMREAD_IGNORE_ORIENTATION) if flags == "unchanged" else cv2.IMREAD_GRAYSCALE
    img = None
    err = ""
    with _captured_stderr() as noise:
        try:
            img = cv2.imdecode(data, mode)
        except cv2.error as e:
            err = (str(e).strip().splitlines() or ["OpenCV error"])[-1]
    if img is None:
        why = err or (noise[0] if noise else "not an image OpenCV can decode")
        raise ImageFileError(f"cannot decode image {p}: {why}")
    h, w = img.shape[:2]
    if w * h > limit:  # a format without a header check
        raise ImageFileError(f"{p}: image is {w} x {h} = {_count(w * h)}, above the limit of "
                             f"{_count(limit)} (--max-pixels {limit})")
    if w < MIN_SIDE or h < MIN_SIDE:
        raise ImageFileError(f"{p}: image is {w} x {h} pixels, too small (at least {MIN_SIDE} x {MIN_SIDE})")
    return img


def declared_response(path: str | os.PathLike) -> str | None:
    """The tone response an image file declares, as a ``DetectParams.response`` string.

    - JPEG: ``'srgb'``. A JPEG holds display-referred (tone-mapped) values: every camera and
      phone writes its JPEGs in sRGB or a curve close to it.
    - PNG: its colour chunks before the image data: ``sRGB`` or ``iCCP`` -> ``'srgb'``;
      ``gAMA`` -> ``'linear'`` for an exponent of 1, else ``'gamma:<g>'`` (the chunk stores
      the encoding exponent ``1/g`` times 100000).
    - anything else, or a PNG without such chunks: None (the detector then estimates it).
    """
    try:
        with open(path, "rb") as f:
            head = f.read(8)
            if head[:3] == b"\xff\xd8\xff":
                return "srgb"
            if head != b"\x89PNG\r\n\x1a\n":
                return None
            for _ in range(64):
                hdr = f.read(8)
                if len(hdr) < 8:
                    return None
                n, kind = struct.unpack(">I4s", hdr)
                if kind in (b"IDAT", b"IEND"):
                    return None
                body = f.read(n)
                f.read(4)  # CRC
                if kind in (b"sRGB", b"iCCP"):
                    return "srgb"
                if kind == b"gAMA" and len(body) == 4:
                    enc = struct.unpack(">I", body)[0]
                    if enc <= 0:
                        return None
                    g = 100000.0 / enc
                    return "linear" if abs(g - 1.0) < 1e-3 else f"gamma:{g:.4f}"
    except OSError:
        return None
    return None


def png_with_response(data: bytes, response: str | None) -> bytes:
    """PNG bytes with a chunk declaring ``response`` (see :func:`declared_response`).

    ``'linear'`` and ``'gamma:<g>'`` add a ``gAMA`` chunk, ``'srgb'`` an ``sRGB`` chunk
    (perceptual intent); None returns ``data`` unchanged. The chunk goes right after IHDR.
    """
    import zlib

    if response is None:
        return data
    if data[:8] != b"\x89PNG\r\n\x1a\n" or data[12:16] != b"IHDR":
        raise ValueError("not a PNG")
    if response == "srgb":
        kind, body = b"sRGB", b"\x00"
    elif response == "linear":
        kind, body = b"gAMA", struct.pack(">I", 100000)
    elif response.startswith("gamma:"):
        kind, body = b"gAMA", struct.pack(">I", int(round(100000.0 / float(response[6:]))))
    else:
        raise ValueError(f"response must be 'linear', 'srgb' or 'gamma:<g>', got {response!r}")
    chunk = struct.pack(">I", len(body)) + kind + body + struct.pack(">I", zlib.crc32(kind + body) & 0xFFFFFFFF)
    end = 8 + 8 + 13 + 4  # signature, IHDR length + type, its 13 bytes, CRC
    return data[:end] + chunk + data[end:]
