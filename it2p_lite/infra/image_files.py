"""Decoding image files as a viewer shows them, or refusing them: ``decode(data)``.

Every image file the package reads is decoded here. The size comes from the header first,
so a decompression bomb (a small file that declares a huge image) is refused before a
pixel is decoded; a JPEG's entropy-coded data is walked code by code, so corrupt data
(which libjpeg decodes half grey with only a warning on stderr) is refused; the EXIF
orientation is applied, so a photo comes out the way up a viewer shows it. What is wrong
raises :class:`ImageFileError` with one line saying what.
"""
from __future__ import annotations

import re
from functools import lru_cache

import numpy as np

MAX_PIXELS = 50_000_000  #: the most pixels (width x height) an image file may declare
FORMATS = "JPEG, PNG, BMP or WebP"  #: what ``decode`` reads


class ImageFileError(ValueError):
    """An image file that is not decoded: the message says why (no file name: the caller's)."""


def decode(data: bytes) -> np.ndarray:
    """The pixels of an image file's bytes as cv2 gives them (BGR or gray; uint8 or
    uint16; alpha dropped), oriented as its EXIF says. Raises :class:`ImageFileError`."""
    import cv2
    if not data:
        raise ImageFileError("empty file (0 bytes), not a readable image")
    why = cut_short(data)
    if why:
        raise ImageFileError(f"{why}, not a readable image")
    kind, width, height = image_size(data)
    if width * height > MAX_PIXELS:
        raise ImageFileError(f"{kind} of {width} x {height} = {width * height:,} pixels, more "
                             f"than the {MAX_PIXELS:,} an image may have; not decoded")
    if kind == "JPEG":
        check_jpeg_data(data)
    try:  # any flags but IMREAD_UNCHANGED apply the EXIF orientation
        im = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_ANYDEPTH | cv2.IMREAD_ANYCOLOR)
    except cv2.error:
        im = None
    if im is None or im.size == 0:
        raise ImageFileError("not a readable image")
    return im


def cut_short(data: bytes) -> str | None:
    """Why the bytes of a JPEG or PNG file end early (a partial download), or None. A cut
    JPEG has no end-of-image marker FF D9 after its last scan; a cut PNG no IEND chunk."""
    if data[:2] == b"\xff\xd8":
        end = data.rstrip(b"\0")
        if not end.endswith(b"\xff\xd9") and end.rfind(b"\xff\xd9") < end.rfind(b"\xff\xda"):
            return "truncated JPEG (no end-of-image marker)"
    elif data[:8] == b"\x89PNG\r\n\x1a\n" and b"IEND" not in data[-4096:]:
        return "truncated PNG (no IEND chunk)"
    return None


# ---------------------------------------------------------------- sizes from the headers
def image_size(data: bytes) -> tuple[str, int, int]:
    """(format, width, height) as the file's header declares them, nothing decoded."""
    if data[:2] == b"\xff\xd8":
        frame = next((s for s in jpeg_segments(data) if s[0] in _SOF), None)
        if frame is None:
            raise ImageFileError("JPEG without a frame header (SOF), not a readable image")
        height, width = int.from_bytes(frame[1][1:3], "big"), int.from_bytes(frame[1][3:5], "big")
        if not width or not height:
            raise ImageFileError(f"JPEG declares {width} x {height} pixels, not a readable image")
        return "JPEG", width, height
    if data[:8] == b"\x89PNG\r\n\x1a\n" and data[12:16] == b"IHDR":
        return "PNG", int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big")
    if data[:2] == b"BM" and len(data) >= 26:
        if int.from_bytes(data[14:18], "little") == 12:  # OS/2 header: 16-bit sizes
            return "BMP", int.from_bytes(data[18:20], "little"), int.from_bytes(data[20:22], "little")
        w, h = (abs(int.from_bytes(data[k:k + 4], "little", signed=True)) for k in (18, 22))
        return "BMP", w, h
    if data[:4] == b"RIFF" and data[8:12] == b"WEBP" and len(data) >= 30:
        chunk = data[12:16]
        if chunk == b"VP8 ":
            return ("WebP", int.from_bytes(data[26:28], "little") & 0x3FFF,
                    int.from_bytes(data[28:30], "little") & 0x3FFF)
        if chunk == b"VP8L":
            bits = int.from_bytes(data[21:25], "little")
            return "WebP", (bits & 0x3FFF) + 1, ((bits >> 14) & 0x3FFF) + 1
        if chunk == b"VP8X":
            return ("WebP", int.from_bytes(data[24:27], "little") + 1,
                    int.from_bytes(data[27:30], "little") + 1)
    raise ImageFileError(f"not a readable image (not a {FORMATS} file)")


# ---------------------------------------------------------------- JPEG structure
_SOF = {0xC0, 0xC1, 0xC2, 0xC3, 0xC5, 0xC6, 0xC7, 0xC9, 0xCA, 0xCB, 0xCD, 0xCE, 0xCF}
_ECS_END = re.compile(rb"\xff[^\x00\xd0-\xd7]")  # the marker that ends entropy-coded data
_RST = re.compile(rb"\xff[\xd0-\xd7]")


class _Corrupt(Exception):
    """Where a JPEG's data goes wrong (turned into an ImageFileError)."""


def jpeg_segments(data: bytes):
    """(marker, payload, end of the entropy-coded data after it or None) of each marker
    segment of a JPEG up to its end-of-image marker."""
    pos, n = 2, len(data)
    while pos < n:
        if data[pos] != 0xFF:
            raise ImageFileError(f"corrupt JPEG data (no marker at byte {pos}), not a readable image")
        while pos + 1 < n and data[pos + 1] == 0xFF:  # fill bytes
            pos += 1
        if pos + 1 >= n:
            break
        marker = data[pos + 1]
        if marker == 0xD9:
            return
        if 0xD0 <= marker <= 0xD7 or marker == 0x01:
            raise ImageFileError(f"corrupt JPEG data (marker FF {marker:02X} outside a scan at "
                                 f"byte {pos}), not a readable image")
        length = int.from_bytes(data[pos + 2:pos + 4], "big")
        if length < 2 or pos + 2 + length > n:
            raise ImageFileError(f"corrupt JPEG data (segment FF {marker:02X} at byte {pos} runs "
                                 "past the end), not a readable image")
        payload, pos = data[pos + 4:pos + 2 + length], pos + 2 + length
        if marker == 0xDA:
            m = _ECS_END.search(data, pos)
            end = m.start() if m else n
            yield marker, payload, (pos, end)
            pos = end
        else:
            yield marker, payload, None


def check_jpeg_data(data: bytes) -> None:
    """Raise :class:`ImageFileError` unless every scan of a Huffman-coded JPEG (baseline,
    extended or progressive) decodes to exactly its blocks: no bad code, no coefficient
    past its band, no data missing or left over, the restart markers in order."""
    frame, tables, restart, scans = None, {}, 0, 0
    nonzero: dict[int, bytearray] = {}  # component -> which coefficients are set (progressive)
    for marker, payload, ecs in jpeg_segments(data):
        if marker in _SOF:
            if marker not in (0xC0, 0xC1, 0xC2):
                raise ImageFileError(f"JPEG coding FF {marker:02X} (lossless, hierarchical or "
                                     "arithmetic) is not read, only Huffman baseline, extended "
                                     "or progressive")
            frame = _frame(payload, progressive=marker == 0xC2)
        elif marker == 0xC4:
            tables.update(_huffman_tables(payload))
        elif marker == 0xDD:
            restart = int.from_bytes(payload[:2], "big")
        elif marker == 0xDA:
            scans += 1
            if frame is None:
                raise ImageFileError("corrupt JPEG data (a scan before the frame header), "
                                     "not a readable image")
            try:
                _check_scan(data, ecs, payload, frame, tables, restart, nonzero)
            except (_Corrupt, IndexError) as e:
                what = str(e) if isinstance(e, _Corrupt) else "a scan header cut short"
                raise ImageFileError(f"corrupt JPEG data ({what} in scan {scans}), "
                                     "not a readable image") from None
    if not scans:
        raise ImageFileError("JPEG without a scan, not a readable image")


def _ceil(a: int, b: int) -> int:
    return -(-a // b)


def _frame(p: bytes, progressive: bool) -> dict:
    n = p[5] if len(p) > 5 else 0
    comps = {p[6 + 3 * k]: (p[7 + 3 * k] >> 4, p[7 + 3 * k] & 15)
             for k in range(n)} if len(p) >= 6 + 3 * n else {}
    if not comps or any(not (1 <= h <= 4 and 1 <= v <= 4) for h, v in comps.values()):
        raise ImageFileError("corrupt JPEG frame header, not a readable image")
    height, width = int.from_bytes(p[1:3], "big"), int.from_bytes(p[3:5], "big")
    return {"width": width, "height": height, "comps": comps, "progressive": progressive,
            "hmax": max(h for h, _ in comps.values()), "vmax": max(v for _, v in comps.values())}


def _huffman_tables(p: bytes) -> dict:
    out, pos = {}, 0
    while pos + 17 <= len(p):
        counts = p[pos + 1:pos + 17]
        symbols = p[pos + 17:pos + 17 + sum(counts)]
        if len(symbols) != sum(counts) or (p[pos] >> 4 == 0 and max(symbols, default=0) > 15):
            raise ImageFileError("corrupt JPEG Huffman table, not a readable image")
        out[(p[pos] >> 4, p[pos] & 15)] = _lookup(bytes(counts), bytes(symbols))
        pos += 17 + len(symbols)
    return out


@lru_cache(maxsize=32)
def _lookup(counts: bytes, symbols: bytes) -> list[int]:
    """A Huffman table as a list over every 16-bit window: code length << 8 | symbol, or 0
    where no code starts the window."""
    table = [0] * 65536
    code, k = 0, 0
    for length in range(1, 17):
        span = 1 << (16 - length)
        for _ in range(counts[length - 1]):
            if code >= 1 << length:
                raise ImageFileError("corrupt JPEG Huffman table, not a readable image")
            table[code * span:(code + 1) * span] = [length << 8 | symbols[k]] * span
            code, k = code + 1, k + 1
        code <<= 1
    return table


def _check_scan(data, ecs, p, frame, tables, restart, nonzero):
    """Decode the Huffman codes of one scan, interval by interval between restart markers."""
    ns = p[0]
    ids, sel = p[1:1 + 2 * ns:2], p[2:2 + 2 * ns:2]
    ss, se, ah, al = p[1 + 2 * ns], p[2 + 2 * ns], p[3 + 2 * ns] >> 4, p[3 + 2 * ns] & 15
    comps = frame["comps"]
    if not ns or len(ids) != ns or any(c not in comps for c in ids):
        raise _Corrupt("a component the frame lacks")
    if not frame["progressive"] and (ss, se, ah) != (0, 63, 0):
        raise _Corrupt("a spectral band in a sequential scan")
    if frame["progressive"]:
        _check_progression(frame, ids, ss, se, ah, al)
    try:
        dc = [tables[(0, t >> 4)] if ss == 0 and ah == 0 else None for t in sel]
        ac = [tables[(1, t & 15)] if se else None for t in sel]
    except KeyError as e:
        raise _Corrupt(f"Huffman table {e.args[0]} used but not defined") from None
    width, height, hmax, vmax = frame["width"], frame["height"], frame["hmax"], frame["vmax"]
    if ns == 1:  # one block per MCU, over the component's own size
        h, v = comps[ids[0]]
        n_mcus = _ceil(_ceil(width * h, hmax), 8) * _ceil(_ceil(height * v, vmax), 8)
        per_mcu = [0]
    else:
        n_mcus = _ceil(width, 8 * hmax) * _ceil(height, 8 * vmax)
        per_mcu = [k for k, c in enumerate(ids) for _ in range(comps[c][0] * comps[c][1])]
    start, end = ecs
    intervals = []
    for k, m in enumerate(_RST.finditer(data, start, end)):
        if data[m.start() + 1] != 0xD0 + k % 8:
            raise _Corrupt(f"restart marker {k} out of order at byte {m.start()}")
        intervals.append((start, m.start()))
        start = m.end()
    intervals.append((start, end))
    size = restart or n_mcus
    if len(intervals) != _ceil(n_mcus, size):
        raise _Corrupt(f"{len(intervals) - 1} restart markers where {_ceil(n_mcus, size) - 1} belong")
    coefs = nonzero.setdefault(ids[0], bytearray(64 * n_mcus)) if frame["progressive"] and se else None
    for k, (a, b) in enumerate(intervals):
        mcus = min(size, n_mcus - k * size)
        buf = data[a:b].replace(b"\xff\x00", b"\xff")
        try:
            if not frame["progressive"]:
                used = _sequential(buf, mcus, per_mcu, dc, ac)
            elif ss == 0:
                used = _dc_first(buf, mcus, per_mcu, dc) if ah == 0 else mcus * len(per_mcu)
            elif ah == 0:
                used = _ac_first(buf, range(k * size, k * size + mcus), ac[0], ss, se, coefs)
            else:
                used = _ac_refine(buf, range(k * size, k * size + mcus), ac[0], ss, se, coefs)
        except _Corrupt as e:
            raise _Corrupt(f"{e.args[0]} near byte {a + e.args[1] // 8}") from None
        left = len(buf) * 8 - used
        if left < 0:
            raise _Corrupt(f"its blocks' data ends early, at byte {b}")
        if left >= 8:
            raise _Corrupt(f"{left // 8} bytes left over before byte {b}")


def _check_progression(frame, ids, ss, se, ah, al):
    """A progressive scan's band and bits follow those before it, as libjpeg checks."""
    if se > 63 or ss > se or (ss == 0) != (se == 0) or (ss and len(ids) > 1) or al > 13 \
            or (ah and al != ah - 1):
        raise _Corrupt("a bad progression")
    bits = frame.setdefault("bits", {})  # component -> the Al each coefficient was sent to
    for c in ids:
        sent = bits.setdefault(c, [-1] * 64)
        if ss and sent[0] < 0:
            raise _Corrupt(f"AC coefficients of component {c} before its DC")
        for k in range(ss, se + 1):
            if ah != max(sent[k], 0):
                raise _Corrupt(f"an inconsistent progression (component {c}, coefficient {k})")
            sent[k] = al


_PAD = bytes(300)  # zero bits past the end: one block's worth (64 codes of at most 32 bits)


def _sequential(buf: bytes, mcus: int, per_mcu, dc, ac) -> int:
    """The bits that ``mcus`` MCUs of baseline / extended Huffman codes take."""
    data, end, mask = buf + _PAD, len(buf) * 8, (1 << 64) - 1
    acc = nbits = i = used = 0
    for _ in range(mcus):
        for c in per_mcu:
            if nbits < 32:
                acc = (acc << 32 | int.from_bytes(data[i:i + 4], "big")) & mask
                i += 4
                nbits += 32
            e = dc[c][acc >> (nbits - 16) & 0xFFFF]
            if not e:
                raise _Corrupt("a bad Huffman code", used)
            n = (e >> 8) + (e & 0xFF)  # the DC symbol is the size of the difference
            nbits -= n
            used += n
            table, k = ac[c], 1
            while k < 64:
                if nbits < 32:
                    acc = (acc << 32 | int.from_bytes(data[i:i + 4], "big")) & mask
                    i += 4
                    nbits += 32
                e = table[acc >> (nbits - 16) & 0xFFFF]
                if not e:
                    raise _Corrupt("a bad Huffman code", used)
                size = e & 15
                n = (e >> 8) + size
                nbits -= n
                used += n
                if size:
                    k += (e >> 4 & 15) + 1
                elif e & 0xF0 == 0xF0:  # ZRL: 16 zeros
                    k += 16
                else:  # EOB
                    break
            if k > 64:
                raise _Corrupt("a coefficient past the 64th", used)
        if used > end:
            return used
    return used


def _dc_first(buf: bytes, mcus: int, per_mcu, dc) -> int:
    """The bits of a progressive JPEG's first DC scan: one DC code per block."""
    data, end = buf + _PAD, len(buf) * 8
    acc = nbits = i = used = 0
    for _ in range(mcus):
        for c in per_mcu:
            if nbits < 32:
                acc = (acc << 32 | int.from_bytes(data[i:i + 4], "big")) & 0xFFFFFFFFFFFFFFFF
                i += 4
                nbits += 32
            e = dc[c][acc >> (nbits - 16) & 0xFFFF]
            if not e:
                raise _Corrupt("a bad Huffman code", used)
            n = (e >> 8) + (e & 0xFF)
            nbits -= n
            used += n
        if used > end:
            return used
    return used


class _BitReader:
    """The bits of ``buf`` one code or field at a time (zeros past its end)."""

    def __init__(self, buf: bytes):
        self.data, self.end = buf + _PAD, len(buf) * 8
        self.acc = self.nbits = self.i = self.used = 0

    def fill(self):
        if self.nbits < 32:
            self.acc = (self.acc << 32 | int.from_bytes(self.data[self.i:self.i + 4], "big")) \
                & 0xFFFFFFFFFFFFFFFF
            self.i += 4
            self.nbits += 32

    def code(self, table) -> int:
        """The next Huffman code's symbol."""
        self.fill()
        e = table[self.acc >> (self.nbits - 16) & 0xFFFF]
        if not e:
            raise _Corrupt("a bad Huffman code", self.used)
        self.nbits -= e >> 8
        self.used += e >> 8
        return e & 0xFF

    def bits(self, n: int) -> int:
        """The next ``n`` bits (n <= 16) as an unsigned int."""
        self.fill()
        self.nbits -= n
        self.used += n
        return self.acc >> self.nbits & ((1 << n) - 1)

    def past_end(self) -> bool:
        return self.used > self.end or self.i > len(self.data) - 8


def _ac_first(buf: bytes, blocks: range, table, ss: int, se: int, coefs: bytearray) -> int:
    """The bits of a progressive JPEG's first scan of the AC band ``ss..se`` of one
    component; marks in ``coefs`` the coefficients it sets."""
    r = _BitReader(buf)
    eobrun = 0
    for block in blocks:
        if eobrun:
            eobrun -= 1
            continue
        base, k = block * 64, ss
        while k <= se:
            rs = r.code(table)
            run, size = rs >> 4, rs & 15
            if size:
                k += run
                if k > se:
                    raise _Corrupt("a coefficient past its band", r.used)
                coefs[base + k] = 1
                r.bits(size)
            elif run == 15:
                k += 15
            else:
                eobrun = (1 << run) + (r.bits(run) if run else 0) - 1
                break
            k += 1
        if r.past_end():
            break
    return r.used


def _ac_refine(buf: bytes, blocks: range, table, ss: int, se: int, coefs: bytearray) -> int:
    """The bits of a progressive JPEG's refinement scan of the AC band ``ss..se`` of one
    component (a correction bit per coefficient already set, as libjpeg reads them)."""
    r = _BitReader(buf)
    eobrun = 0
    for block in blocks:
        base, k = block * 64, ss
        if not eobrun:
            while k <= se:
                rs = r.code(table)
                run, size = rs >> 4, rs & 15
                if size:
                    if size != 1:
                        raise _Corrupt("a bad Huffman code", r.used)
                    r.bits(1)
                elif run != 15:
                    eobrun = (1 << run) + (r.bits(run) if run else 0)
                    break
                while k <= se:  # past the set coefficients and ``run`` zero ones
                    if coefs[base + k]:
                        r.bits(1)
                    elif run == 0:
                        break
                    else:
                        run -= 1
                    k += 1
                if size:
                    if k > se:
                        raise _Corrupt("a coefficient past its band", r.used)
                    coefs[base + k] = 1
                k += 1
        if eobrun:
            for j in range(k, se + 1):
                if coefs[base + j]:
                    r.bits(1)
            eobrun -= 1
        if r.past_end():
            break
    return r.used
