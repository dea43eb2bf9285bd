"""Map images an attacker might hand over: other formats named .png, odd bit depths, files that
are not files, images far larger than their few bytes on disk.

References are independent of the decoder: PNGs written by Pillow or by the small encoder here
(its own filters and Adam7 passes), the expected layers computed from the samples written with
the rule docs/maps.md states (a channel is set where its sample is nonzero, at the image's bit
depth; grey is red, green and blue; a palette index is its entry; alpha is ignored), and the
peaks measured with tracemalloc or under an address-space limit.
"""

from __future__ import annotations

import os
import struct
import subprocess
import zlib
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from tests.cli_errors import assert_one_error_line
from tests.shared import traced_peak
from tests.test_limits import run_limited
from uavqirl.model import limits
from uavqirl.model.scenarios.scenario import Scenario, ScenarioError
from uavqirl.model.world import maps

SIGNATURE = b"\x89PNG\r\n\x1a\n"
ADAM7 = ((0, 0, 8, 8), (4, 0, 8, 8), (0, 4, 4, 8), (2, 0, 4, 4), (0, 2, 2, 4), (1, 0, 2, 2),
         (0, 1, 1, 2))
SAMPLES = {0: 1, 2: 3, 3: 1, 4: 2, 6: 4}


# ---------------------------------------------------------------------------------------------
# A PNG encoder of its own (filters 0-4, Adam7), and a scenario over an image
# ---------------------------------------------------------------------------------------------
def chunk(kind: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))


def pack_row(row: np.ndarray, depth: int) -> bytes:
    """One row of samples (width x samples, flattened) as PNG packs them: big-endian 16-bit
    samples, low depths packed from the most significant bit, the last byte padded."""
    flat = row.ravel()
    if depth == 16:
        return flat.astype(">u2").tobytes()
    if depth == 8:
        return flat.astype(np.uint8).tobytes()
    per = 8 // depth
    padded = np.zeros(-(-flat.size // per) * per, dtype=np.int64)
    padded[:flat.size] = flat
    shifts = 8 - depth * (np.arange(per) + 1)
    return (padded.reshape(-1, per) << shifts).sum(axis=1).astype(np.uint8).tobytes()


def paeth(a: int, b: int, c: int) -> int:
    p = a + b - c
    pa, pb, pc = abs(p - a), abs(p - b), abs(p - c)
    return a if pa <= pb and pa <= pc else b if pb <= pc else c


def filtered(rows: list[bytes], bpp: int, filters: tuple[int, ...]) -> bytes:
    if filters == (0,):
        return b"".join(b"\0" + row for row in rows)
    out, prev = bytearray(), bytes(len(rows[0]) if rows else 0)
    for r, row in enumerate(rows):
        ft = filters[r % len(filters)]
        out.append(ft)
        for i, x in enumerate(row):
            a = row[i - bpp] if i >= bpp else 0
            b = prev[i]
            c = prev[i - bpp] if i >= bpp else 0
            pred = (0, a, b, (a + b) // 2, paeth(a, b, c))[ft]
            out.append((x - pred) % 256)
        prev = row
    return bytes(out)


def encode(samples: np.ndarray, depth: int, colour: int, *, interlace: bool = False,
           filters: tuple[int, ...] = (0,), palette: list[tuple[int, int, int]] | None = None,
           idat: bytes | None = None) -> bytes:
    """A PNG of ``samples`` (height, width, samples a pixel), written by hand."""
    h, w, _ = samples.shape
    bpp = max(1, SAMPLES[colour] * depth // 8)
    passes = ADAM7 if interlace else ((0, 0, 1, 1),)
    data = b""
    for x0, y0, dx, dy in passes:
        sub = samples[y0::dy, x0::dx]
        if sub.size:
            data += filtered([pack_row(row, depth) for row in sub], bpp, filters)
    out = SIGNATURE + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, depth, colour, 0, 0,
                                                     int(interlace)))
    if palette is not None:
        out += chunk(b"PLTE", b"".join(bytes(c) for c in palette))
    out += chunk(b"IDAT", zlib.compress(data) if idat is None else idat)
    return out + chunk(b"IEND", b"")


def expected_channels(samples: np.ndarray, colour: int,
                      palette: list[tuple[int, int, int]] | None = None) -> np.ndarray:
    """The rule: (height, width, 3) bool, red, green, blue set."""
    if colour == 3:
        assert palette is not None
        return np.array(palette)[samples[..., 0]] != 0
    if colour in (0, 4):
        return np.repeat(samples[..., :1] != 0, 3, axis=2)
    return samples[..., :3] != 0


def layers_as_channels(city: maps.CityMap) -> np.ndarray:
    """The map's layers back as the image's (row, column, red/green/blue) channels."""
    return np.stack([city.no_fly.T[::-1], city.buildings.T[::-1], city.landing.T[::-1]],
                    axis=2)


def scenario_text(cells: tuple[int, int], image: str) -> str:
    n1, n2 = cells
    return (f'name = "attack"\n[area]\nx_m = [0, {20 * n1}]\ny_m = [0, {20 * n2}]\n'
            f"cells = [{n1}, {n2}]\n[uav]\naltitude_m = 100\nspeed_mps = 10\nslot_s = 2\n"
            "max_flight_s = 200\nstart_m = [10, 10]\ndestination_m = [30, 30]\n[channel]\n"
            "carrier_hz = 2e9\nbandwidth_hz = 10e6\n[rewards]\ndestination_factor = 10.0\n"
            "[[users]]\nposition_m = [5, 5]\npower_w = 1.0\nnoise_w = 1.0\n"
            f'bandwidth_hz = 1e5\n[map]\nimage = "{image}"\n')


def one_bit_png(width: int, height: int) -> bytes:
    """An all-zero one-bit grey PNG, compressed row by row (a few hundred KB at most)."""
    row = bytes(1 + (width + 7) // 8)
    packer = zlib.compressobj(9)
    data = b"".join(packer.compress(row) for _ in range(height)) + packer.flush()
    return (SIGNATURE + chunk(b"IHDR", struct.pack(">IIBBBBB", width, height, 1, 0, 0, 0, 0))
            + chunk(b"IDAT", data) + chunk(b"IEND", b""))


@pytest.fixture(scope="module")
def bomb(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A 60000 x 60000 one-bit PNG: 437 KB on disk, 3.6e9 pixels."""
    path = tmp_path_factory.mktemp("bomb") / "bomb.png"
    path.write_bytes(one_bit_png(60000, 60000))
    return path


# ---------------------------------------------------------------------------------------------
# One rule for every bit depth and colour type
# ---------------------------------------------------------------------------------------------
def random_samples(rng: np.random.Generator, shape: tuple[int, int, int], depth: int
                   ) -> np.ndarray:
    """Mostly zeros, many of the rest small (1..255 of a 16-bit sample: only the low byte)."""
    top = (1 << depth) - 1
    values = rng.integers(1, top + 1, size=shape)
    small = rng.integers(1, min(top, 255) + 1, size=shape)
    values = np.where(rng.random(shape) < 0.5, small, values)
    return np.where(rng.random(shape) < 0.5, 0, values)


CASES = [(depth, colour) for colour, depths in
         {0: (1, 2, 4, 8, 16), 2: (8, 16), 3: (1, 2, 4, 8), 4: (8, 16), 6: (8, 16)}.items()
         for depth in depths]


@pytest.mark.parametrize("interlace", [False, True], ids=["plain", "adam7"])
@pytest.mark.parametrize(("depth", "colour"), CASES, ids=[f"{d}bit-type{c}" for d, c in CASES])
def test_every_depth_and_colour_type_follows_one_rule(tmp_path: Path, depth: int, colour: int,
                                                      interlace: bool) -> None:
    rng = np.random.default_rng(depth * 10 + colour)
    w, h = 11, 9  # odd sizes: partial bytes of low depths, short Adam7 passes
    palette = None
    if colour == 3:
        n = 1 << depth
        palette = [(int(r), int(g), int(b)) for r, g, b in
                   np.where(rng.random((n, 3)) < 0.5, 0, rng.integers(1, 256, (n, 3)))]
        palette[0] = (0, 0, 0)
        samples = rng.integers(0, n, size=(h, w, 1))
    else:
        samples = random_samples(rng, (h, w, SAMPLES[colour]), depth)
    path = tmp_path / "m.png"
    path.write_bytes(encode(samples, depth, colour, interlace=interlace, filters=(0, 1, 2, 3, 4),
                            palette=palette))
    got = layers_as_channels(maps.read_png(path, (w, h)))
    np.testing.assert_array_equal(got, expected_channels(samples, colour, palette))


def test_16_bit_colour_with_only_a_low_byte_is_set(tmp_path: Path) -> None:
    # 48-bit RGB red = 200 of 65535: nonzero, a no-fly cell (Pillow's 8-bit view reads 0)
    samples = np.zeros((1, 3, 3), dtype=np.int64)
    samples[0, 0] = (200, 0, 0)
    samples[0, 1] = (0, 1, 0)
    samples[0, 2] = (0, 0, 255)
    path = tmp_path / "m.png"
    path.write_bytes(encode(samples, 16, 2))
    city = maps.read_png(path, (3, 1))
    assert city.no_fly.tolist() == [[True], [False], [False]]
    assert city.buildings.tolist() == [[False], [True], [False]]
    assert city.landing.tolist() == [[False], [False], [True]]


@pytest.mark.parametrize("mode", ["1", "L", "I;16", "P", "RGB", "RGBA", "LA", "PA"])
def test_images_written_by_pillow_follow_the_rule(tmp_path: Path, mode: str) -> None:
    rng = np.random.default_rng(3)
    rgb = np.where(rng.random((7, 12, 3)) < 0.6, 0, rng.integers(1, 256, (7, 12, 3)))
    alpha = rng.integers(0, 256, (7, 12))
    grey = np.where(rng.random((7, 12)) < 0.5, 0, rng.integers(1, 65536, (7, 12)))
    if mode == "RGB":
        image, expect = Image.fromarray(rgb.astype(np.uint8), "RGB"), rgb != 0
    elif mode == "RGBA":  # alpha ignored, a transparent pixel included
        image = Image.fromarray(np.dstack([rgb, alpha]).astype(np.uint8), "RGBA")
        expect = rgb != 0
    elif mode in ("L", "LA", "1"):
        g8 = (grey % 256).astype(np.uint8) if mode != "1" else np.where(grey > 0, 255, 0)
        image = Image.fromarray(g8.astype(np.uint8), "L")
        image = image.convert("1") if mode == "1" else image
        if mode == "LA":
            image.putalpha(Image.fromarray(alpha.astype(np.uint8), "L"))
        expect = np.repeat((g8 != 0)[..., None], 3, axis=2)
    elif mode == "I;16":
        image = Image.fromarray(grey.astype(np.uint16))
        assert image.mode == "I;16"
        expect = np.repeat((grey != 0)[..., None], 3, axis=2)
    else:  # a palette, with transparency in PA (ignored)
        index = rng.integers(0, 6, (7, 12)).astype(np.uint8)
        colours = [(0, 0, 0), (255, 0, 0), (0, 3, 0), (0, 0, 9), (1, 1, 0), (0, 200, 200)]
        image = Image.fromarray(index, "P")
        image.putpalette([v for c in colours for v in c])
        if mode == "PA":
            image.info["transparency"] = 1
        expect = np.array(colours)[index] != 0
    path = tmp_path / "m.png"
    image.save(path, format="PNG")
    got = layers_as_channels(maps.read_png(path, (12, 7)))
    np.testing.assert_array_equal(got, expect)


# ---------------------------------------------------------------------------------------------
# Not a PNG, not a file, not a valid PNG
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("fmt", ["BMP", "GIF", "WEBP", "TIFF", "JPEG"])
def test_other_formats_named_png_are_refused(tmp_path: Path, fmt: str) -> None:
    pixels = np.zeros((8, 8, 3), dtype=np.uint8)
    pixels[2, 2] = (255, 255, 255)  # a JPEG's artefacts around it would read as no-fly
    try:
        Image.fromarray(pixels, "RGB").save(tmp_path / "m.png", format=fmt)
    except (KeyError, OSError):  # pragma: no cover - a Pillow built without it
        pytest.skip(f"this Pillow cannot write {fmt}")
    (tmp_path / "s.toml").write_text(scenario_text((8, 8), "m.png"), encoding="utf-8")
    with pytest.raises(ScenarioError) as err:
        Scenario.load(tmp_path / "s.toml")
    assert err.value.key == "map.image"
    assert f"not a PNG (a {fmt} image)" in str(err.value)
    assert str(tmp_path / "m.png") in str(err.value)


def test_a_jpeg_named_png_is_one_line_at_the_command_line(tmp_path: Path) -> None:
    Image.new("RGB", (8, 8), (250, 250, 250)).save(tmp_path / "m.png", format="JPEG")
    (tmp_path / "s.toml").write_text(scenario_text((8, 8), "m.png"), encoding="utf-8")
    res = run_limited("scenario", "validate", str(tmp_path / "s.toml"))
    assert_one_error_line(res.returncode, res.stdout, res.stderr, "map.image = \"m.png\"",
                          "not a PNG (a JPEG image)")


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="FIFOs: POSIX")
def test_a_fifo_is_refused_without_being_opened(tmp_path: Path) -> None:
    # Opening a FIFO for reading waits for a writer: the command would hang.
    os.mkfifo(tmp_path / "m.png")
    (tmp_path / "s.toml").write_text(scenario_text((8, 8), "m.png"), encoding="utf-8")
    try:
        res = run_limited("scenario", "validate", str(tmp_path / "s.toml"), timeout=60)
    except subprocess.TimeoutExpired:  # pragma: no cover - the defect
        pytest.fail("scenario validate hung on a FIFO as map.image")
    assert_one_error_line(res.returncode, res.stdout, res.stderr, "map.image",
                          "it is a FIFO, not a regular file")


@pytest.mark.parametrize(("make", "what"), [
    (lambda p: p.mkdir(), "it is a folder"),
    (lambda p: p.symlink_to("/dev/null"), "it is a device"),
])
def test_other_non_regular_files_are_refused(tmp_path: Path, make: object, what: str) -> None:
    assert callable(make)
    make(tmp_path / "m.png")
    with pytest.raises(ValueError, match=what):
        maps.read_png(tmp_path / "m.png", (8, 8))


def _good() -> bytes:
    return encode(np.ones((4, 5, 3), dtype=np.int64), 8, 2)


@pytest.mark.parametrize(("data", "fragment"), [
    (b"", "not a PNG"),
    (SIGNATURE, "no IHDR chunk"),
    (_good()[:40], "ends"),
    (_good()[:-12], "before its IEND chunk"),
    (_good()[:30] + b"\0" + _good()[31:], "bad checksum in the IHDR chunk"),
    (encode(np.ones((4, 5, 3), dtype=np.int64), 8, 2, idat=zlib.compress(bytes(40))),
     "cut short"),
    (encode(np.ones((4, 5, 3), dtype=np.int64), 8, 2, idat=zlib.compress(bytes(4 * 16 + 9))),
     "more image data"),
    (encode(np.ones((4, 5, 3), dtype=np.int64), 8, 2, idat=b"not zlib"), "corrupt image data"),
    (encode(np.ones((4, 5, 3), dtype=np.int64), 8, 2, idat=zlib.compress(b"\x07" * 64)),
     "unknown filter type 7"),
    (encode(np.ones((4, 5, 1), dtype=np.int64), 8, 3), "without a PLTE chunk"),
    (encode(np.full((4, 5, 1), 3), 8, 3, palette=[(1, 1, 1)]), "palette index 3"),
    (SIGNATURE + chunk(b"IHDR", struct.pack(">IIBBBBB", 5, 4, 3, 2, 0, 0, 0)),
     "bit depth 3 with colour type 2"),
])
def test_corrupt_pngs_are_one_line_errors(tmp_path: Path, data: bytes, fragment: str) -> None:
    path = tmp_path / "m.png"
    path.write_bytes(data)
    with pytest.raises(ValueError, match=fragment) as err:
        maps.read_png(path, (5, 4))
    assert "\n" not in str(err.value)


def test_a_bad_checksum_in_the_image_data_is_refused(tmp_path: Path) -> None:
    data = bytearray(_good())
    at = data.index(b"IDAT") + 4
    data[at] ^= 0xFF
    (tmp_path / "m.png").write_bytes(bytes(data))
    with pytest.raises(ValueError, match=r"bad checksum in a b'IDAT' chunk|corrupt image data"):
        maps.read_png(tmp_path / "m.png", (5, 4))


# ---------------------------------------------------------------------------------------------
# Sizes from the header, before decoding
# ---------------------------------------------------------------------------------------------
def test_the_header_gives_the_size_of_a_bomb_without_decoding_it(bomb: Path) -> None:
    assert bomb.stat().st_size < 500_000
    header = maps.png_header(bomb, (60000, 60000))
    assert (header.width, header.height, header.bit_depth) == (60000, 60000, 1)
    with pytest.raises(ValueError, match=r"60000 x 60000 pixels .* 8 x 8 cells"):
        maps.read_png(bomb, (8, 8))


def test_a_bomb_of_the_grid_size_is_refused_before_decoding(
        bomb: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(limits.MEMORY_LIMIT_ENV, "100MB")
    with pytest.raises(limits.MemoryLimitError, match=r"decoding the 60000 x 60000 image"):
        maps.read_png(bomb, (60000, 60000))


@pytest.mark.slow
@pytest.mark.parametrize("command", ["validate", "show", "plan", "sweep"])
def test_a_bomb_in_a_scenario_is_one_line(bomb: Path, tmp_path: Path, command: str) -> None:
    scenario = tmp_path / "s.toml"
    scenario.write_text(scenario_text((60000, 60000), str(bomb)), encoding="utf-8")
    argv = {"validate": ["scenario", "validate", str(scenario)],
            "show": ["scenario", "show", str(scenario)],
            "plan": ["plan", str(scenario), "--objective", "return"]}.get(command)
    if argv is None:
        sweep = tmp_path / "sw.toml"
        sweep.write_text(f'[sweep]\nepisodes = 10\nseeds = 1\nscenarios = ["{scenario}"]\n'
                         '[[sweep.algorithm]]\nname = "qirl"\n', encoding="utf-8")
        argv = ["sweep", str(sweep), "--out", str(tmp_path / "out")]
    res = run_limited(*argv, env={limits.MEMORY_LIMIT_ENV: "1GiB"})
    assert "MemoryError" not in res.stderr, res.stderr
    assert "DecompressionBomb" not in res.stderr, res.stderr
    assert_one_error_line(res.returncode, res.stdout, res.stderr, str(scenario),
                          "area.cells = [60000, 60000]", "memory limit")
    assert not (tmp_path / "out").exists()


def test_a_13000_pixel_png_is_refused_before_decoding(tmp_path: Path) -> None:
    (tmp_path / "m.png").write_bytes(one_bit_png(13000, 13000))
    scenario = tmp_path / "s.toml"
    scenario.write_text(scenario_text((13000, 13000), "m.png"), encoding="utf-8")
    # 1.7e8 pixels: decoding alone would take over half a GB; the child has less room than that
    res = run_limited("scenario", "validate", str(scenario),
                      env={limits.MEMORY_LIMIT_ENV: "100MB"})
    assert "MemoryError" not in res.stderr, res.stderr
    assert_one_error_line(res.returncode, res.stdout, res.stderr, str(scenario),
                          "area.cells = [13000, 13000]", "loading the scenario", "100MB")


@pytest.mark.slow
@pytest.mark.parametrize(("depth", "colour", "interlace"),
                         [(8, 2, False), (16, 2, False), (16, 6, False), (8, 0, True),
                          (16, 0, False), (1, 0, False), (4, 3, False), (16, 4, False),
                          (8, 4, True)])
def test_the_decoding_estimate_bounds_its_peak(tmp_path: Path, depth: int, colour: int,
                                               interlace: bool) -> None:
    w = h = 600
    palette = [(0, 0, 0), (9, 0, 0)] * 8 if colour == 3 else None
    samples = np.random.default_rng(0).integers(0, 2, size=(h, w, SAMPLES[colour]))
    path = tmp_path / "m.png"
    path.write_bytes(encode(samples, depth, colour, interlace=interlace, palette=palette))
    maps.read_png(path, (w, h))  # warm: the compiled filters
    ratio = maps.png_map_bytes(maps.png_header(path, (w, h))) / traced_peak(
        lambda: maps.read_png(path, (w, h)))
    assert 1.0 <= ratio <= 2.0, ratio


def test_decoding_checks_the_limit_it_is_told(tmp_path: Path,
                                              monkeypatch: pytest.MonkeyPatch) -> None:
    (tmp_path / "m.png").write_bytes(one_bit_png(300, 200))
    need = maps.png_map_bytes(maps.png_header(tmp_path / "m.png", (300, 200)))
    monkeypatch.setenv(limits.MEMORY_LIMIT_ENV, str(need))
    assert maps.read_png(tmp_path / "m.png", (300, 200)).cells == (300, 200)
    monkeypatch.setenv(limits.MEMORY_LIMIT_ENV, str(need - 1))
    with pytest.raises(limits.MemoryLimitError, match="UAVQIRL_MEMORY_LIMIT="):
        maps.read_png(tmp_path / "m.png", (300, 200))


def test_python_sees_a_memory_error_of_both_kinds(tmp_path: Path,
                                                  monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(limits.MEMORY_LIMIT_ENV, "1MB")
    (tmp_path / "m.png").write_bytes(one_bit_png(400, 400))
    (tmp_path / "s.toml").write_text(scenario_text((400, 400), "m.png"), encoding="utf-8")
    with pytest.raises(limits.MemoryLimitError) as err:
        Scenario.load(tmp_path / "s.toml")
    assert isinstance(err.value, ScenarioError)
    assert err.value.key == "area.cells"

