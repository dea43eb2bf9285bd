"""Reading a map's PNG: the header first, then which colour channels each pixel sets.

`read_header` checks, before anything is decoded, that the path is a regular file (a FIFO, a
device or a folder is refused without being opened for reading), that the file is a PNG (its
signature: any other format is "not a PNG", whatever its name) and what its IHDR chunk says
(width, height, bit depth, colour type, interlace). `decode_bytes` is what decoding it takes,
from those sizes alone, so that the caller can check the size against the grid and the memory
limit before `channels_set` decodes.

The rule, one for every bit depth and colour type (docs/maps.md): a pixel sets a colour channel
when that channel's sample is nonzero at the image's own bit depth (1 to 16 bits); a grey sample
is its own red, green and blue; a palette index stands for its palette entry's red, green and
blue; alpha (an alpha channel or a ``tRNS`` chunk) is ignored. The decoder is the package's own
(zlib and the five PNG filters, Adam7 interlacing included), streamed, so that no file reads or
inflates beyond the size its header states.
"""

from __future__ import annotations

import os
import stat
import struct
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import BinaryIO

import numba
import numpy as np

from uavqirl.model.arrays import BoolArray

__all__ = ["SIGNATURE", "PngHeader", "channels_set", "decode_bytes", "read_header"]

SIGNATURE = b"\x89PNG\r\n\x1a\n"
"""The eight bytes every PNG file starts with."""

_COLOUR_TYPES = {0: (1, (1, 2, 4, 8, 16)), 2: (3, (8, 16)), 3: (1, (1, 2, 4, 8)),
                 4: (2, (8, 16)), 6: (4, (8, 16))}  # colour type: samples a pixel, bit depths
_ADAM7 = ((0, 0, 8, 8), (4, 0, 8, 8), (0, 4, 4, 8), (2, 0, 4, 4), (0, 2, 2, 4), (1, 0, 2, 2),
          (0, 1, 1, 2))  # (x0, y0, dx, dy) of the seven passes
_PIECE = 1 << 16  # bytes read (and inflated) at a time


@dataclass(frozen=True)
class PngHeader:
    """What a PNG's IHDR chunk states: size in pixels, bit depth, colour type, interlace."""

    width: int
    height: int
    bit_depth: int
    colour_type: int
    interlaced: bool

    @property
    def samples(self) -> int:
        """Samples a pixel holds (grey 1, grey + alpha 2, RGB 3, RGBA 4, palette 1)."""
        return _COLOUR_TYPES[self.colour_type][0]

    def passes(self) -> list[tuple[int, int, int, int, int, int]]:
        """(x0, y0, dx, dy, width, height) of each non-empty pass (one without interlacing)."""
        if not self.interlaced:
            return [(0, 0, 1, 1, self.width, self.height)]
        out = []
        for x0, y0, dx, dy in _ADAM7:
            w, h = -(-(self.width - x0) // dx), -(-(self.height - y0) // dy)
            if w > 0 and h > 0:
                out.append((x0, y0, dx, dy, w, h))
        return out

    def row_bytes(self, width: int) -> int:
        """Bytes of one filtered row of ``width`` pixels, its filter byte excluded."""
        return -(-width * self.samples * self.bit_depth // 8)

    def raw_bytes(self) -> int:
        """Bytes of the inflated image data: every pass's rows, each with its filter byte."""
        return sum(h * (1 + self.row_bytes(w)) for *_, w, h in self.passes())


def _not_regular(path: Path) -> str | None:
    """Why ``path`` cannot be read as an image file without opening it; None if it can."""
    try:
        mode = os.stat(path).st_mode
    except OSError as err:
        return f"cannot read the image: {err.strerror or err}"
    if stat.S_ISREG(mode):
        return None
    kind = ("a folder" if stat.S_ISDIR(mode) else "a FIFO" if stat.S_ISFIFO(mode) else
            "a device" if stat.S_ISCHR(mode) or stat.S_ISBLK(mode) else
            "a socket" if stat.S_ISSOCK(mode) else "not a regular file")
    return f"cannot read the image: it is {kind}, not a regular file"


def _open(path: Path) -> BinaryIO:
    """``path`` opened for reading, refused unless it is a regular file.

    Checked twice: by its name before opening (so a FIFO is never opened), and by the open
    file itself (opened without blocking, in case the path changed in between).
    """
    why = _not_regular(path)
    if why is not None:
        raise ValueError(why)
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0))
    except OSError as err:
        raise ValueError(f"cannot read the image: {err.strerror or err}") from None
    if not stat.S_ISREG(os.fstat(fd).st_mode):  # replaced between the two looks
        os.close(fd)
        raise ValueError("cannot read the image: it is not a regular file")
    return os.fdopen(fd, "rb")


def read_header(path: str | Path) -> PngHeader:
    """The IHDR of the PNG at ``path`` (its first 33 bytes; nothing else is read).

    Raises ValueError (one line) for a path that is not a regular file, a file that is not a PNG
    (its signature), and a header that is malformed or states a size, depth or colour type
    that PNG does not allow.
    """
    with _open(Path(path)) as fh:
        head = fh.read(33)
    if head[:8] != SIGNATURE:
        return _refuse_format(head)
    if len(head) < 33 or head[12:16] != b"IHDR" or struct.unpack(">I", head[8:12])[0] != 13:
        raise ValueError("not a valid PNG: no IHDR chunk after the signature")
    if zlib.crc32(head[12:29]) != struct.unpack(">I", head[29:33])[0]:
        raise ValueError("not a valid PNG: bad checksum in the IHDR chunk")
    width, height, depth, colour, compression, filtering, interlace = struct.unpack(
        ">IIBBBBB", head[16:29])
    if not (0 < width < 2**31 and 0 < height < 2**31):
        raise ValueError(f"not a valid PNG: its header gives {width} x {height} pixels")
    if colour not in _COLOUR_TYPES or depth not in _COLOUR_TYPES[colour][1]:
        raise ValueError(f"not a valid PNG: bit depth {depth} with colour type {colour}")
    if compression != 0 or filtering != 0 or interlace not in (0, 1):
        raise ValueError(f"not a valid PNG: compression {compression}, filter method "
                         f"{filtering}, interlace {interlace}")
    return PngHeader(width, height, depth, colour, interlace == 1)


def _refuse_format(head: bytes) -> PngHeader:
    known = ((b"\xff\xd8\xff", "JPEG"), (b"BM", "BMP"), (b"GIF8", "GIF"), (b"II*\0", "TIFF"),
             (b"MM\0*", "TIFF"))
    name = next((n for magic, n in known if head.startswith(magic)), None)
    if name is None and head[:4] == b"RIFF" and head[8:12] == b"WEBP":
        name = "WEBP"
    what = f"a {name} image" if name else "its first bytes are not the PNG signature"
    raise ValueError(f"not a PNG ({what}); map.image must be a PNG file")


def decode_bytes(header: PngHeader) -> int:
    """An upper bound of what `channels_set` allocates at its peak, from the header alone."""
    n = header.width * header.height
    # The inflated data and the pieces on their way; the result and a pass's channels (three
    # bools each), with a margin; a 16-bit sample's two bytes merged (a byte a sample), grey
    # compared (a bool), low depths unpacked (a byte and a temporary).
    extra = header.samples if header.bit_depth == 16 else 0
    extra += (header.colour_type in (0, 4)) + 2 * (header.bit_depth < 8)
    return header.raw_bytes() + 3 * _PIECE + n * (8 + extra)


def channels_set(path: str | Path, header: PngHeader) -> BoolArray:
    """Which colour channels each pixel sets: bool (height, width, 3), red, green, blue.

    The rule in the module docstring. Raises ValueError (one line) for a file whose chunks or
    image data are corrupt, cut short or longer than the header states.
    """
    raw, palette = _inflate(Path(path), header)
    out = np.zeros((header.height, header.width, 3), dtype=np.bool_)
    bpp = max(1, header.samples * header.bit_depth // 8)
    at = 0
    for x0, y0, dx, dy, w, h in header.passes():
        rb = header.row_bytes(w)
        bad = _unfilter(raw, at, h, rb, bpp)
        if bad >= 0:
            kind = int(raw[at + bad * (rb + 1)])
            raise ValueError(f"not a valid PNG: unknown filter type {kind}")
        rows = raw[at:at + h * (rb + 1)].reshape(h, rb + 1)[:, 1:]
        out[y0::dy, x0::dx] = _pass_channels(rows, w, header, palette)
        at += h * (rb + 1)
    return out


def _inflate(path: Path, header: PngHeader) -> tuple[np.ndarray, BoolArray | None]:
    """The inflated image data (writable uint8) and the palette's nonzero channels."""
    size = header.raw_bytes()
    raw = np.empty(size, dtype=np.uint8)
    filled, palette = 0, None
    inflater = zlib.decompressobj()
    with _open(path) as fh:
        fh.seek(33)
        while True:
            top = fh.read(8)
            if len(top) < 8:
                raise ValueError("not a valid PNG: the file ends before its IEND chunk")
            length, kind = struct.unpack(">I", top[:4])[0], top[4:]
            crc = zlib.crc32(kind)
            if kind == b"IEND":
                break
            left = length
            while left:
                piece = fh.read(min(left, _PIECE))
                if not piece:
                    raise ValueError(f"not a valid PNG: the file ends inside a {kind!r} chunk")
                left -= len(piece)
                crc = zlib.crc32(piece, crc)
                if kind == b"IDAT":
                    filled = _feed(inflater, piece, raw, filled)
                elif kind == b"PLTE":
                    palette = _palette(piece, length)
            if fh.read(4) != struct.pack(">I", crc):
                raise ValueError(f"not a valid PNG: bad checksum in a {kind!r} chunk")
    if filled < size or not inflater.eof:
        raise ValueError(f"not a valid PNG: its image data is cut short or malformed ({filled} "
                         f"of {size} bytes)")
    if header.colour_type == 3 and palette is None:
        raise ValueError("not a valid PNG: a palette image without a PLTE chunk")
    return raw, palette


def _feed(inflater: zlib._Decompress, data: bytes, raw: np.ndarray, filled: int) -> int:
    """Inflate ``data`` into ``raw`` from ``filled``; refuses more than ``raw`` holds.

    `_PIECE` bytes at a time, so that no piece of a file inflates beyond that at once.
    """
    while True:
        room = raw.size - filled
        most = max(min(room, _PIECE), 1)  # (0 would mean no limit)
        try:
            out = inflater.decompress(data, most)
        except zlib.error as err:
            raise ValueError(f"not a valid PNG: corrupt image data ({err})") from None
        if len(out) > room:
            raise ValueError("not a valid PNG: more image data than its header's size")
        raw[filled:filled + len(out)] = np.frombuffer(out, dtype=np.uint8)
        filled += len(out)
        data = inflater.unconsumed_tail
        if inflater.eof or (not data and len(out) < most):  # nothing left in or pending
            return filled


def _palette(piece: bytes, length: int) -> BoolArray:
    if length % 3 or not 0 < length <= 768 or len(piece) != length:
        raise ValueError(f"not a valid PNG: a PLTE chunk of {length} bytes")
    out: BoolArray = np.frombuffer(piece, dtype=np.uint8).reshape(-1, 3) != 0
    return out


@numba.njit(cache=True)
def _unfilter(data: np.ndarray, at: int, rows: int, rb: int, bpp: int
              ) -> int:  # pragma: no cover - compiled
    """Undo the PNG filters of ``rows`` rows of ``rb`` bytes from ``at``, in place.

    Returns -1, or the first row whose filter type is not 0 to 4.
    """
    for r in range(rows):
        line = at + r * (rb + 1) + 1
        ft = data[line - 1]
        if ft > 4:
            return r
        prior = line - (rb + 1)
        for i in range(rb):
            a = np.int64(data[line + i - bpp]) if i >= bpp else np.int64(0)
            b = np.int64(data[prior + i]) if r > 0 else np.int64(0)
            c = np.int64(data[prior + i - bpp]) if r > 0 and i >= bpp else np.int64(0)
            if ft == 0:
                pred = np.int64(0)
            elif ft == 1:
                pred = a
            elif ft == 2:
                pred = b
            elif ft == 3:
                pred = (a + b) // 2
            else:
                p = a + b - c
                pa, pb, pc = abs(p - a), abs(p - b), abs(p - c)
                pred = a if pa <= pb and pa <= pc else (b if pb <= pc else c)
            data[line + i] = np.uint8((np.int64(data[line + i]) + pred) & 0xFF)
    return -1


def _pass_channels(rows: np.ndarray, width: int, header: PngHeader,
                   palette: BoolArray | None) -> BoolArray:
    """The (rows, width, 3) channels set by one pass's unfiltered rows (the rule above)."""
    depth, samples = header.bit_depth, header.samples
    h = rows.shape[0]
    if depth < 8:  # 1, 2 or 4 bits: grey or palette, several samples to a byte
        per = 8 // depth
        values = np.empty((h, rows.shape[1] * per), dtype=np.uint8)
        for j in range(per):
            values[:, j::per] = (rows >> (8 - depth * (j + 1))) & ((1 << depth) - 1)
        sample = values[:, :width]
    else:  # a sample is nonzero where any of its bytes is
        size = depth // 8
        pixels = rows.reshape(h, width, samples, size)
        sample = pixels[..., 0] if size == 1 else (pixels[..., 0] | pixels[..., 1])
        if samples == 1:
            sample = sample[..., 0]
    if header.colour_type == 3:
        assert palette is not None
        index = np.asarray(sample)
        if int(index.max(initial=0)) >= palette.shape[0]:
            raise ValueError(f"not a valid PNG: a palette index {int(index.max())} beyond its "
                             f"{palette.shape[0]} entries")
        colours: BoolArray = palette[index]
        return colours
    if header.colour_type in (0, 4):  # grey (alpha ignored): red, green and blue alike
        grey = (sample if header.colour_type == 0 else sample[..., 0]) != 0
        out: BoolArray = np.repeat(grey[..., None], 3, axis=2)
        return out
    rgb: BoolArray = sample[..., :3] != 0  # RGB, RGBA (alpha ignored)
    return rgb

