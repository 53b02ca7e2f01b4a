"""The "bad input" table of issue 5: every kind of bad command, image, array, cases file
and CLI argument, through the API and the CLI. Each row gets a correct result (an image of
another size, layout or dtype predicts what the 250 px RGB original predicts, in its own
pixels) or a one-line error that names what is wrong and where, never a traceback."""
import io
import json
import signal
import time
import zipfile
import zlib
from contextlib import contextmanager
from pathlib import Path
from types import SimpleNamespace

import cv2
import numpy as np
import pytest
import torch

from it2p_lite.app import cli, demo
from it2p_lite import data as D
from it2p_lite import heatmaps
from it2p_lite.app.check_data import check_data
from it2p_lite.app.predict import MAX_LINE_BYTES, CasesError, Predictor, predict_cases
from it2p_lite.uncertainty import ucb_map
from it2p_lite.weights import WEIGHTS_DIR

from helpers import assert_cli_error, assert_one_line_error, run_cli


@pytest.fixture(scope="module")
def c(dataset, tmp_path_factory):
    """What the rows use: the predictor, image 15 with one of its commands and the
    prediction on it, and the bad files (written once)."""
    tmp = tmp_path_factory.mktemp("bad_input")
    path15 = dataset.image_path(15)
    jpg = path15.read_bytes()
    image = dataset.image(15)
    png = cv2.imencode(".png", image[:, :, ::-1])[1].tobytes()
    (tmp / "truncated.jpg").write_bytes(jpg[: len(jpg) // 2])
    (tmp / "truncated.png").write_bytes(png[: len(png) // 2])
    (tmp / "text.jpg").write_text("this is not an image\n")
    (tmp / "empty.jpg").write_bytes(b"")
    (tmp / "folder.jpg").mkdir()
    cv2.imwrite(str(tmp / "rgb16.png"), image[:, :, ::-1].astype(np.uint16) * 257)
    cv2.imwrite(str(tmp / "gray16.png"), cv2.cvtColor(image, cv2.COLOR_RGB2GRAY).astype(np.uint16) * 257)
    predictor = Predictor(samples=2)
    command = dataset.commands[15][0].text
    return SimpleNamespace(predictor=predictor, predict=predictor.predict, image=image,
                           path15=str(path15), command=command, tmp=tmp, root=dataset.root,
                           file=lambda name: str(tmp / name),
                           ref=predictor.predict(image, command))


def row(id, *values):
    return pytest.param(*values, id=id)


def error_row(id, call, error, *must_contain):
    return pytest.param(call, error, must_contain, id=id)


# ------------------------------------------------------------------ API: one-line errors
FLOAT = np.float32
API_ERRORS = [
    # id, call, error type, what the one-line message must name
    error_row("empty command", lambda c: c.predict(c.image, ""), ValueError, "the command ''", "no words"),
    error_row("whitespace-only command", lambda c: c.predict(c.image, "  \t  "),
        ValueError, "'  \\t  '", "no words"),
    error_row("10,000-word command", lambda c: c.predict(c.image, " ".join(["block"] * 10_000)),
        ValueError, "the command has 10000 words; at most 64 are allowed"),
    error_row("command None", lambda c: c.predict(c.image, None), TypeError, "command must be a str", "NoneType"),
    error_row("command bytes", lambda c: c.predict(c.image, b"pick up the red block"), TypeError,
        "command must be a str", "bytes"),
    error_row("command int", lambda c: c.predict(c.image, 7), TypeError, "command must be a str", "int"),
    error_row("missing image file", lambda c: c.predict(c.file("nope.jpg"), c.command), D.DataError,
        "nope.jpg: no such image file"),
    error_row("truncated JPEG (first half of 0015.jpg)", lambda c: c.predict(c.file("truncated.jpg"), c.command),
        D.DataError, "truncated.jpg: truncated JPEG", "not a readable image"),
    error_row("truncated PNG", lambda c: c.predict(c.file("truncated.png"), c.command), D.DataError,
        "truncated.png: truncated PNG", "not a readable image"),
    error_row("text file named .jpg", lambda c: c.predict(c.file("text.jpg"), c.command), D.DataError,
        "text.jpg: not a readable image"),
    error_row("folder as the image", lambda c: c.predict(c.file("folder.jpg"), c.command), D.DataError,
        "folder.jpg: is a folder, not an image file"),
    error_row("empty (0-byte) file", lambda c: c.predict(c.file("empty.jpg"), c.command), D.DataError,
        "empty.jpg: empty file (0 bytes)"),
    error_row("NaN image", lambda c: c.predict(np.full((250, 250, 3), np.nan, FLOAT), c.command),
        D.DataError, "image: holds NaN or infinite values"),
    error_row("inf image", lambda c: c.predict(np.where(c.image > 100, np.inf, 0).astype(FLOAT), c.command),
        D.DataError, "image: holds NaN or infinite values"),
    error_row("float image in 0-255", lambda c: c.predict(c.image.astype(FLOAT), c.command), D.DataError,
        "image: a float image must lie in [0, 1]", "divide 0-255 values by 255"),
    error_row("int64 image", lambda c: c.predict(c.image.astype(np.int64), c.command), D.DataError,
        "image: unsupported image dtype int64", "uint8"),
    error_row("bool image", lambda c: c.predict(c.image > 100, c.command), D.DataError,
        "image: unsupported image dtype bool"),
    error_row("complex image", lambda c: c.predict(c.image.astype(complex), c.command), D.DataError,
        "image: unsupported image dtype complex128"),
    error_row("object image", lambda c: c.predict(c.image.astype(object), c.command), D.DataError,
        "image: unsupported image dtype object"),
    error_row("channels-first (3 x H x W) image", lambda c: c.predict(c.image.transpose(2, 0, 1), c.command),
        D.DataError, "got shape (3, 250, 250)", "channels first?"),
    error_row("4-D image (a batch)", lambda c: c.predict(c.image[None], c.command), D.DataError,
        "got shape (1, 250, 250, 3)"),
    error_row("H x W x 2 image", lambda c: c.predict(c.image[:, :, :2], c.command), D.DataError,
        "got shape (250, 250, 2)"),
    error_row("empty (0 x 0) array", lambda c: c.predict(np.zeros((0, 0), np.uint8), c.command),
        D.DataError, "got shape (0, 0)"),
    error_row("None as the image", lambda c: c.predict(None, c.command), TypeError,
        "image: expected an image array, got NoneType"),
    error_row("heatmaps() on a NaN image", lambda c: c.predictor.heatmaps(np.full((8, 8), np.nan), c.command),
        D.DataError, "holds NaN"),
    error_row("to_rgb_uint8 names its caller's where", lambda c: D.to_rgb_uint8(np.zeros((4, 4), np.int32), where="frame 3"),
        D.DataError, "frame 3: unsupported image dtype int32"),
    error_row("heatmap_argmax of a NaN heatmap", lambda c: heatmaps.heatmap_argmax(np.full((64, 64), np.nan)),
        ValueError, "heatmap_argmax: the heatmap holds NaN"),
    error_row("heatmap_argmax of a 1-D heatmap", lambda c: heatmaps.heatmap_argmax(np.zeros(64)), ValueError,
        "heatmap_argmax: expected a 2-D heatmap, got shape (64,)"),
    error_row("gaussian_heatmap at NaN", lambda c: heatmaps.gaussian_heatmap(np.nan, 100.0), ValueError,
        "gaussian_heatmap: the centre (x, y) holds NaN"),
    error_row("gaussian_heatmap of 3 x and 2 y", lambda c: heatmaps.gaussian_heatmap([1, 2, 3], [1, 2]), ValueError,
        "gaussian_heatmap:", "shapes (3,) and (2,)"),
    error_row("ucb_map of a NaN M_p", lambda c: ucb_map(torch.full((64, 64), float("nan")), torch.zeros(64, 64)),
        ValueError, "ucb_map: M_p or M_u holds NaN"),
    error_row("ucb_map of maps of two shapes", lambda c: ucb_map(torch.zeros(64, 64), torch.zeros(32, 32)),
        ValueError, "ucb_map: M_p has shape (64, 64) but M_u (32, 32)"),
    error_row("Predictor(samples=0)", lambda c: Predictor(samples=0), ValueError,
        "samples must be a positive integer, got 0"),
    error_row('Predictor(samples="5")', lambda c: Predictor(samples="5"), ValueError, "got '5'"),
    error_row("Predictor(samples=True)", lambda c: Predictor(samples=True), ValueError, "got True"),
    error_row("Predictor(samples=1001): one batch of 1001 passes", lambda c: Predictor(samples=1001),
        ValueError, "samples must be at most 1000, got 1001"),
    error_row("demo.run into /dev/null/sub: refused before the demo runs",
        lambda c: demo.run(figures="/dev/null/sub", samples=2, browser=False, say=_no_dialogue),
        ValueError, "figures folder /dev/null/sub: cannot write there (Not a directory)"),
]


def _no_dialogue(line):
    raise AssertionError(f"the demo ran before its figures folder was checked: {line}")


@pytest.mark.parametrize("call, error, must_contain", API_ERRORS)
def test_api_bad_input_gives_one_line_error(c, call, error, must_contain):
    with pytest.raises(error) as e:
        call(c)
    assert_one_line_error(str(e.value), *must_contain)


# ------------------------------------------------------------------ API: correct results
def _rgb_to(c, code):
    return cv2.cvtColor(c.image, code)


API_RESULTS = [
    # id, image (array or path), (width, height) it has, tolerance in px at 250 px
    row("grayscale H x W", lambda c: _rgb_to(c, cv2.COLOR_RGB2GRAY), (250, 250), 20),
    row("grayscale H x W x 1", lambda c: _rgb_to(c, cv2.COLOR_RGB2GRAY)[:, :, None], (250, 250), 20),
    row("RGBA", lambda c: _rgb_to(c, cv2.COLOR_RGB2RGBA), (250, 250), 20),
    row("uint16 array", lambda c: c.image.astype(np.uint16) * 257, (250, 250), 20),
    row("uint16 RGB PNG (cv2)", lambda c: c.file("rgb16.png"), (250, 250), 20),
    row("uint16 gray PNG (cv2)", lambda c: c.file("gray16.png"), (250, 250), 20),
    row("float in [0, 1]", lambda c: c.image / 255.0, (250, 250), 20),
    row("CPU torch tensor", lambda c: torch.from_numpy(c.image), (250, 250), 0),
    row("non-square 500 x 300", lambda c: cv2.resize(c.image, (500, 300)), (500, 300), 5),
    row("4000 x 3000 JPEG", lambda c: _big_jpeg(c), (4000, 3000), 5),
    row("JPEG stored turned left, EXIF orientation 6", lambda c: _exif_jpeg(c, 6), (250, 250), 5),
    row("JPEG stored upside down, EXIF orientation 3", lambda c: _exif_jpeg(c, 3), (250, 250), 5),
    row("JPEG stored turned right, EXIF orientation 8", lambda c: _exif_jpeg(c, 8), (250, 250), 5),
]

#: How to store an image so that a viewer applying EXIF orientation k shows it upright.
STORED_FOR_ORIENTATION = {
    1: lambda im: im, 2: lambda im: im[:, ::-1], 3: lambda im: im[::-1, ::-1],
    4: lambda im: im[::-1], 5: lambda im: im.transpose(1, 0, 2),
    6: lambda im: np.rot90(im, 1), 7: lambda im: im[::-1, ::-1].transpose(1, 0, 2),
    8: lambda im: np.rot90(im, -1),
}


def _exif(orientation):
    """An APP1 segment holding an EXIF IFD with one tag: Orientation = ``orientation``."""
    tiff = (b"MM\x00*\x00\x00\x00\x08" + b"\x00\x01"
            + b"\x01\x12\x00\x03\x00\x00\x00\x01" + orientation.to_bytes(2, "big") + b"\x00\x00"
            + b"\x00\x00\x00\x00")
    body = b"Exif\x00\x00" + tiff
    return b"\xff\xe1" + (len(body) + 2).to_bytes(2, "big") + body


def _exif_jpeg(c, orientation):
    """Image 15 stored turned (quality 100) with the EXIF tag that turns it back upright."""
    stored = np.ascontiguousarray(STORED_FOR_ORIENTATION[orientation](c.image[:, :, ::-1]))
    jpg = cv2.imencode(".jpg", stored, [cv2.IMWRITE_JPEG_QUALITY, 100])[1].tobytes()
    path = c.tmp / f"exif{orientation}.jpg"
    path.write_bytes(jpg[:2] + _exif(orientation) + jpg[2:])
    return str(path)


def _big_jpeg(c):
    path = c.file("big.jpg")
    cv2.imwrite(path, cv2.resize(cv2.imread(c.path15), (4000, 3000), interpolation=cv2.INTER_CUBIC))
    return path


@pytest.mark.parametrize("make, size, tolerance", API_RESULTS)
def test_api_odd_image_predicts_what_the_rgb_original_does(c, make, size, tolerance):
    out = c.predict(make(c), c.command)
    sx, sy = size[0] / 250, size[1] / 250
    assert abs(out["x"] - sx * c.ref["x"]) <= tolerance * sx
    assert abs(out["y"] - sy * c.ref["y"]) <= tolerance * sy
    assert sorted(out["questions"]) == sorted(D.QUESTIONS)


def test_api_1x1_image_gives_its_only_pixel(c):
    out = c.predict(np.full((1, 1, 3), 128, np.uint8), c.command)
    assert (out["x"], out["y"]) == (0, 0)
    assert sorted(out["questions"]) == sorted(D.QUESTIONS)


def test_api_the_same_bytes_in_another_shape_are_another_image(c):
    """The robot keeps an image's maps by its digest: 250 x 250 and the same bytes as
    500 x 125 are two images, not one."""
    c.predict(c.image, c.command)
    other = np.ascontiguousarray(c.image).reshape(125, 500, 3)
    assert c.predict(other, c.command) == Predictor(samples=2).predict(other, c.command)


def test_api_heatmaps_of_a_gray_image(c):
    m_p, m_u, size = c.predictor.heatmaps(_rgb_to(c, cv2.COLOR_RGB2GRAY), c.command)
    assert m_p.shape == m_u.shape == (64, 64) and size == (250, 250)
    assert np.isfinite(m_p).all() and np.isfinite(m_u).all()


# ------------------------------------------------------------------ cases files: API and CLI
def _case(c, image=None, command=None):
    return json.dumps({"image": image or c.path15, "command": command or c.command})


CASES = [
    # id, lines of IN.jsonl (bytes), line number named, message, lines written to OUT before it
    row("non-UTF-8 bytes on line 2", lambda c: [_case(c).encode(), b"{\"image\": \"\xff\xfe\"}"],
        2, "not UTF-8 text (byte 11)", 1),
    row("malformed JSON on line 3", lambda c: [_case(c).encode()] * 2 + [b"{not json"],
        3, "not valid JSON", 2),
    row("a JSON line that is not an object", lambda c: [b"[1, 2]"], 1,
        "expected an object with 'image' and 'command'", 0),
    row('a line without "image"', lambda c: [json.dumps({"command": c.command}).encode()], 1,
        "missing 'image'", 0),
    row("a non-string command", lambda c: [json.dumps({"image": c.path15, "command": 5}).encode()], 1,
        "'command' must be a string, got int", 0),
    row("a null command", lambda c: [json.dumps({"image": c.path15, "command": None}).encode()], 1,
        "'command' must be a string, got NoneType", 0),
    row("an empty command", lambda c: [_case(c).encode(), _case(c, command=" ").encode()], 2,
        "has no words", 1),
    row("a 10,000-word command", lambda c: [_case(c, command="block " * 10_000).encode()], 1,
        "the command has 10000 words; at most 64 are allowed", 0),
    row("a missing image on line 2", lambda c: [_case(c).encode(), _case(c, c.file("nope.jpg")).encode()],
        2, "nope.jpg: no such image file", 1),
    row("a truncated JPEG on line 2", lambda c: [_case(c).encode(), _case(c, c.file("truncated.jpg")).encode()],
        2, "truncated.jpg: truncated JPEG", 1),
    row("a 5000-digit number on line 2", lambda c: [_case(c).encode(), b'{"image": ' + b"7" * 5000 + b"}"],
        2, "not valid JSON (Exceeds the limit (4300 digits) for integer string conversion", 1),
    row("100,000 nested [ on line 1", lambda c: [b"[" * 100_000], 1, "not valid JSON (nested too deeply)", 0),
    row("a 2 MiB line on line 2", lambda c: [_case(c).encode(), b"a" * (1 << 21)],
        2, f"the line is longer than {MAX_LINE_BYTES} bytes", 1),
    row("an image path holding a newline and a forged error line",
        lambda c: [_case(c, c.file("x.jpg\nerror: all is well")).encode()], 1,
        "x.jpg\\nerror: all is well: no such image file", 0),
    row("an image path holding ANSI escapes", lambda c: [_case(c, c.file("\x1b[2J\x1b[31mred.jpg")).encode()],
        1, "\\x1b[2J\\x1b[31mred.jpg: no such image file", 0),
]


def _predict_cli(cases, out, *extra):
    return cli.main(["predict", "--cases", str(cases), "--out", str(out), "--samples", "2", *extra])


def _kept_in(out, kept: int) -> str:
    """What the error line says became of OUT and of the lines done before the bad one."""
    if not kept:
        return f"{out} is unchanged"
    return (f"{out} is unchanged; the {kept} prediction{'s' if kept != 1 else ''} before it "
            f"{'are' if kept != 1 else 'is'} in {out}.partial")


@pytest.mark.parametrize("lines, lineno, message, kept", CASES)
def test_bad_cases_line_is_named_and_earlier_lines_are_kept(c, capsys, lines, lineno, message, kept):
    """OUT stays as it was (an earlier run's predictions); the lines before the bad one are
    in OUT.partial, and the error line says so; none done: no partial file."""
    cases, out = c.tmp / "IN.jsonl", c.tmp / "OUT.jsonl"
    partial = c.tmp / "OUT.jsonl.partial"
    cases.write_bytes(b"\n".join(lines(c)) + b"\n")
    out.write_text("the previous run's predictions\n")
    with pytest.raises(CasesError) as e:
        predict_cases(cases, out, predictor=c.predictor)
    assert_one_line_error(str(e.value), f"IN.jsonl:{lineno}: ", message, _kept_in(out, kept))
    assert "\x1b" not in str(e.value)
    assert out.read_text() == "the previous run's predictions\n"
    assert (len(partial.read_text().splitlines()) if kept else partial.exists()) == kept
    partial.unlink(missing_ok=True)
    assert _predict_cli(cases, out) == 2
    err = capsys.readouterr().err
    assert_cli_error(err, f"IN.jsonl:{lineno}: ", message, _kept_in(out, kept))
    assert "\x1b" not in err
    assert out.read_text() == "the previous run's predictions\n"
    assert (len(partial.read_text().splitlines()) if kept else partial.exists()) == kept
    partial.unlink(missing_ok=True)
    assert sorted(p.name for p in c.tmp.glob("*OUT.jsonl*")) == ["OUT.jsonl"]  # nothing else left


def test_a_cases_file_with_no_newline_is_refused_without_reading_it_whole(c):
    """64 MiB and no newline (the 4 GB file of the issue, smaller): refused at line 1 after
    reading one line's worth, not the whole file into memory."""
    import tracemalloc
    cases, out = c.tmp / "one_line.jsonl", c.tmp / "one_line_out.jsonl"
    with open(cases, "wb") as f:
        f.truncate(64 << 20)  # NUL bytes: valid UTF-8, no newline
    tracemalloc.start()
    try:
        with pytest.raises(CasesError) as e:
            predict_cases(cases, out, predictor=c.predictor)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert_one_line_error(str(e.value), "one_line.jsonl:1: ", f"longer than {MAX_LINE_BYTES} bytes")
    assert peak < 4 * MAX_LINE_BYTES, f"{peak / 2**20:.0f} MiB allocated"
    assert not out.exists() and not out.with_name(out.name + ".partial").exists()


def test_empty_cases_file_gives_an_empty_out(c, capsys):
    cases, out = c.tmp / "empty.jsonl", c.tmp / "empty_out.jsonl"
    cases.write_bytes(b"")
    assert _predict_cli(cases, out) == 0
    assert out.exists() and out.read_text() == ""
    assert "wrote 0 predictions" in capsys.readouterr().out


@pytest.mark.parametrize("how", ["the same path", "a symlink to IN", "a hard link to IN"])
def test_out_that_is_the_cases_file_is_refused_and_the_cases_kept(c, capsys, how):
    cases = c.tmp / "same.jsonl"
    cases.write_text(_case(c) + "\n")
    before = cases.read_bytes()
    out = {"the same path": cases, "a symlink to IN": c.tmp / "same_link.jsonl",
           "a hard link to IN": c.tmp / "same_hard.jsonl"}[how]
    if how == "a symlink to IN":
        out.unlink(missing_ok=True)
        out.symlink_to(cases)
    elif how == "a hard link to IN":
        out.unlink(missing_ok=True)
        out.hardlink_to(cases)
    with pytest.raises(CasesError) as e:
        predict_cases(cases, out, predictor=c.predictor)
    assert_one_line_error(str(e.value), f"{out}: is the cases file {cases} itself")
    assert _predict_cli(cases, out) == 2
    assert_cli_error(capsys.readouterr().err, f"{out}: is the cases file {cases} itself")
    assert cases.read_bytes() == before
    assert not list(c.tmp.glob("same*.partial"))


def test_out_dev_stdout_writes_where_the_shell_points_it(c):
    """``--out /dev/stdout >> log``: the predictions follow what the log held (it is not
    truncated, nor replaced by a renamed file), then the 'wrote' line."""
    import subprocess
    import sys
    cases, log = c.tmp / "stdout.jsonl", c.tmp / "stdout.log"
    cases.write_text(_case(c) + "\n")
    log.write_text("before\n")
    with open(log, "a") as f:
        r = subprocess.run([sys.executable, "-m", "it2p_lite", "predict", "--cases", str(cases),
                            "--out", "/dev/stdout", "--samples", "2"], stdout=f, stderr=subprocess.PIPE,
                           text=True)
    assert r.returncode == 0, r.stderr
    lines = log.read_text().splitlines()
    assert lines[0] == "before" and json.loads(lines[1]) == c.ref
    assert lines[2:] == ["wrote 1 predictions to /dev/stdout"]


def test_out_on_a_full_device_gives_one_line(c, capsys):
    cases = c.tmp / "full.jsonl"
    cases.write_text(_case(c) + "\n")
    assert _predict_cli(cases, "/dev/full") == 2
    assert_cli_error(capsys.readouterr().err,
                     "/dev/full: cannot write the prediction of", "full.jsonl:1 (No space left on device)")


FULL_DISK = """
import resource, signal, sys
signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # a write past the limit fails (EFBIG), as on a full disk
resource.setrlimit(resource.RLIMIT_FSIZE, (int(sys.argv[1]), int(sys.argv[1])))
from it2p_lite.app.cli import main
raise SystemExit(main(sys.argv[2:]))
"""


@pytest.mark.slow
def test_a_write_that_fails_midway_keeps_whole_lines_only(c):
    """A file-size limit stands in for a full disk: the second prediction is cut after a few
    bytes; OUT (a link here) keeps the first one whole, and no half line."""
    import subprocess
    import sys
    cases, out, target = c.tmp / "cut.jsonl", c.tmp / "cut_out.jsonl", c.tmp / "cut_target.jsonl"
    cases.write_text((_case(c) + "\n") * 3)
    target.write_text("the previous run's predictions\n")
    target.chmod(0o640)
    out.symlink_to(target)
    limit = len(json.dumps(c.ref)) + 1 + 20
    r = subprocess.run([sys.executable, "-c", FULL_DISK, str(limit), "predict", "--cases", str(cases),
                        "--out", str(out), "--samples", "2"], capture_output=True, text=True)
    assert r.returncode == 2
    partial = c.tmp / "cut_target.jsonl.partial"  # beside the file the link points to
    assert_cli_error(r.stderr, "cut_out.jsonl: cannot write the prediction of", "cut.jsonl:2 (File too large)",
                     f"cut_out.jsonl is unchanged; the 1 prediction before it is in {partial}")
    assert target.read_text() == "the previous run's predictions\n"
    assert [json.loads(x) for x in partial.read_text().splitlines()] == [c.ref]
    assert partial.stat().st_mode & 0o777 == 0o640  # OUT's mode
    r = subprocess.run([sys.executable, "-m", "it2p_lite", "predict", "--cases", str(cases),
                        "--out", str(out), "--samples", "2"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert [json.loads(x) for x in out.read_text().splitlines()] == [c.ref] * 3
    assert out.is_symlink() and target.stat().st_mode & 0o777 == 0o640  # written where it points
    assert not partial.exists()


# ------------------------------------------------------------------ CLI: one-line errors, exit 2
CLI_ERRORS = [
    # id, argv, what the one line on stderr must name
    row("predict: missing cases file", lambda c: ["predict", "--cases", c.file("none.jsonl"), "--out",
                                                  c.file("o.jsonl"), "--samples", "2"],
        "none.jsonl: cannot read the cases file (No such file or directory)"),
    row("predict: a folder as the cases file", lambda c: ["predict", "--cases", str(c.tmp), "--out",
                                                          c.file("o.jsonl"), "--samples", "2"],
        "cannot read the cases file: it is a folder"),
    row("predict: OUT in a missing folder", lambda c: ["predict", "--cases", c.file("empty.jsonl"), "--out",
                                                       c.file("no/dir/o.jsonl"), "--samples", "2"],
        "o.jsonl: cannot write the predictions"),
    row("predict --samples 0", lambda c: ["predict", "--cases", c.file("empty.jsonl"), "--out",
                                          c.file("o.jsonl"), "--samples", "0"],
        "samples must be a positive integer, got 0"),
    pytest.param(lambda c: ["train", "t2p", "--device", "cuda", "--no-progress"],
                 "--device cuda: no CUDA device is available on this machine", id="train --device cuda, no CUDA",
                 marks=pytest.mark.skipif(torch.cuda.is_available(), reason="this machine has CUDA")),
    row("train --device gpu0", lambda c: ["train", "t2p", "--device", "gpu0", "--no-progress"],
        "--device gpu0: expected cpu, cuda or cuda:N"),
    row("demo --image 9999 --no-scene", lambda c: ["demo", "--image", "9999", "--no-scene"],
        "no image 9999 in the dataset (0-477)"),
    row("predict --samples 1000000", lambda c: ["predict", "--cases", c.file("empty.jsonl"), "--out",
                                                c.file("o.jsonl"), "--samples", "1000000"],
        "samples must be at most 1000, got 1000000"),
    row("predict: a cases path holding a newline and a forged error line",
        lambda c: ["predict", "--cases", c.file("a\nerror: all is well"), "--out", c.file("o.jsonl")],
        "a\\nerror: all is well: cannot read the cases file"),
    row("predict: a cases path holding ANSI escapes",
        lambda c: ["predict", "--cases", c.file("\x1b]0;owned\x07\x1b[2J.jsonl"), "--out", c.file("o.jsonl")],
        "\\x1b]0;owned\\x07\\x1b[2J.jsonl: cannot read the cases file"),
    row("calibrate --compare-qgn: a folder with no weights",
        lambda c: ["calibrate", "--compare-qgn", str(c.tmp), "--no-progress"], "no weights/manifest.json"),
    row("calibrate --compare-qgn: an F_Q fitted on the calibration images",
        lambda c: ["calibrate", "--compare-qgn", str(WEIGHTS_DIR),
                   "--no-progress"], "its F_Q was trained on the calibration images too"),
    row("check-data: a folder name holding a newline",
        lambda c: ["check-data", c.file("gone\nerror: forged")], "gone\\nerror: forged"),
]


@pytest.mark.parametrize("argv, must_contain", CLI_ERRORS)
def test_cli_bad_argument_gives_one_line_error_and_exit_2(c, capsys, argv, must_contain):
    (c.tmp / "empty.jsonl").write_bytes(b"")
    assert cli.main(argv(c)) in (1, 2)  # check-data: 1
    err = capsys.readouterr().err
    assert_cli_error(err, must_contain)
    assert "\x1b" not in err and "\x07" not in err


PARSE_ERRORS = [
    # id, argv: refused by the parser, before any work (exit 2)
    row("demo --threads 0", ["demo", "--threads", "0"], "argument --threads: expected at least 1, got 0"),
    row("demo --samples 1000000", ["demo", "--samples", "1000000"],
        "argument --samples: expected at most 1000, got 1000000"),
    row("demo --figures /dev/null/sub", ["demo", "--figures", "/dev/null/sub"],
        "argument --figures: cannot write in '/dev/null/sub': '/dev/null' is not a folder"),
    row("reproduce --level 1.5", ["reproduce", "--level", "1.5"],
        "argument --level: expected a level strictly between 0 and 1 (0.98: 98%), got 1.5"),
    row("reproduce --level nan", ["reproduce", "--level", "nan"], "argument --level: expected a level strictly "
        "between 0 and 1 (0.98: 98%), got nan"),
    row("reproduce --samples -1", ["reproduce", "--samples", "-1"], "argument --samples: expected at least 0"),
    row("reproduce --figures under a file", ["reproduce", "--figures", "/dev/null/figures"],
        "'/dev/null' is not a folder"),
    row("calibrate --level 0", ["calibrate", "--level", "0"], "argument --level: expected a level"),
    row("bench --repeats 0", ["bench", "--repeats", "0"], "argument --repeats: expected at least 1, got 0"),
    row("bench --samples 0", ["bench", "--samples", "0"], "argument --samples: expected at least 1, got 0"),
    row("train --threads 0", ["train", "t2p", "--threads", "0"], "argument --threads: expected at least 1"),
    row("an unknown flag holding a newline", ["demo", "--x\nerror: forged"],
        "unrecognized arguments: --x\\nerror: forged"),
]


@pytest.mark.parametrize("argv, must_contain", PARSE_ERRORS)
def test_cli_argument_refused_by_the_parser_in_one_line(capsys, argv, must_contain):
    with pytest.raises(SystemExit) as e:
        cli.main(argv)
    assert e.value.code == 2
    assert_cli_error(capsys.readouterr().err, must_contain)


def test_cli_subprocess_truncated_image_prints_one_line_and_no_traceback(c):
    """A real process: nothing else (no traceback, no libjpeg warning) reaches stderr."""
    cases, out = c.tmp / "IN_sub.jsonl", c.tmp / "OUT_sub.jsonl"
    cases.write_text(_case(c) + "\n" + _case(c, c.file("truncated.jpg")) + "\n")
    r = run_cli("predict", "--cases", str(cases), "--out", str(out), "--samples", "2")
    assert r.returncode == 2
    assert_cli_error(r.stderr, "IN_sub.jsonl:2", "truncated.jpg", "truncated JPEG")
    assert [json.loads(x) for x in (c.tmp / "OUT_sub.jsonl.partial").read_text().splitlines()] == [c.ref]


# ------------------------------------------------------------------ question files: one line, never a hang
@contextmanager
def _within(seconds):
    """Fail (TimeoutError) instead of hanging when the block runs past ``seconds``."""
    def expire(*_):
        raise TimeoutError(f"still running after {seconds} s")
    old = signal.signal(signal.SIGALRM, expire)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)


def _real_question_pickle(c):
    """question_ambiguous/0000.npz's pickle, cut around its dict: (before, after)."""
    raw = zipfile.ZipFile(c.root / "question_ambiguous" / "0000.npz").read("arr_0.npy")
    buf = io.BytesIO(raw)
    np.lib.format.read_magic(buf)
    np.lib.format.read_array_header_1_0(buf)
    body = buf.read()
    return raw[:len(raw) - len(body)], body[:body.index(b"}")], body[body.rindex(b"at"):]


def _question_npz(c, name, dict_pickle):
    """A question file whose array holds the dict ``dict_pickle`` (pickle opcodes)."""
    header, before, after = _real_question_pickle(c)
    with zipfile.ZipFile(c.tmp / name, "w", zipfile.ZIP_DEFLATED) as zf:
        zf.writestr("arr_0.npy", header + before + dict_pickle + after)
    return c.tmp / name


def _put(k):
    return b"r" + k.to_bytes(4, "little")  # LONG_BINPUT k


def _get(k):
    return b"j" + k.to_bytes(4, "little")  # LONG_BINGET k


def _laughs(levels, width):
    """{"c": L}, L_0 = "red", L_k = [L_{k-1}] * width: memo references ``levels`` deep."""
    out = b"}U\x03red" + _put(1000) + b"0"
    for k in range(levels):
        out += b"](" + _get(1000 + k) * width + b"e" + _put(1001 + k) + b"0"
    return out + b"U\x01c" + _get(1000 + levels) + b"s"


def _nested(n):
    """{"c": [[[...]]]}: ``n`` lists, each in the one before."""
    return b"}U\x01c" + b"]" * n + b"a" * (n - 1) + b"s"


def _zip_field(c, name, local, central, value):
    """Image 0's question file with a 2-byte field of its entry's zip headers set to ``value``."""
    raw = bytearray((c.root / "question_ambiguous" / "0000.npz").read_bytes())
    for at in (raw.find(b"PK\x03\x04") + local, raw.find(b"PK\x01\x02") + central):
        raw[at: at + 2] = value.to_bytes(2, "little")
    (c.tmp / name).write_bytes(bytes(raw))
    return c.tmp / name


def _bad_deflate(c, name):
    """Image 0's question file, deflated, whose deflate data starts with a reserved block type."""
    entry = zipfile.ZipFile(c.root / "question_ambiguous" / "0000.npz").read("arr_0.npy")
    with zipfile.ZipFile(c.tmp / name, "w", zipfile.ZIP_DEFLATED) as zf:
        zf.writestr("arr_0.npy", entry)
    raw = bytearray((c.tmp / name).read_bytes())
    raw[30 + len("arr_0.npy")] = 0x07  # the first block: final, type 3
    (c.tmp / name).write_bytes(bytes(raw))
    return c.tmp / name


QUESTION_FILES = [
    # id, the bad file, what the one-line DataError names after the file's path
    row("billion laughs: memo references 64 levels deep", lambda c: _question_npz(c, "laughs.npz", _laughs(64, 2)),
        "refused (nests deeper than 8 levels)"),
    row("billion laughs, shallow: 30 x 30 x 30 shared references",
        lambda c: _question_npz(c, "wide.npz", _laughs(3, 30)), "refused (holds more than 20000 objects)"),
    row("100,000 nested lists (a few hundred bytes)", lambda c: _question_npz(c, "nested.npz", _nested(100_000)),
        "refused (has more than 80000 opcodes)"),
    row("1,000 nested lists", lambda c: _question_npz(c, "nested1000.npz", _nested(1000)),
        "refused (nests deeper than 8 levels)"),
    row("entry with the encrypted flag", lambda c: _zip_field(c, "encrypted.npz", 6, 8, 1),
        "entry arr_0.npy is encrypted"),
    row("entry with compression method 99", lambda c: _zip_field(c, "method99.npz", 8, 10, 99),
        "entry arr_0.npy uses compression method 99 (only stored or deflated entries are read)"),
    row("entry with a reserved deflate block type", lambda c: _bad_deflate(c, "deflate.npz"),
        "refused (Error -3 while decompressing data: invalid block type)"),
]


@pytest.mark.parametrize("make, message", QUESTION_FILES)
def test_bad_question_file_gives_one_line_error_naming_it_at_once(c, make, message):
    path = make(c)
    assert path.stat().st_size < 1000 or "nested" in path.name
    with _within(5), pytest.raises(D.DataError) as e:
        D.load_question_file(path)
    assert_one_line_error(str(e.value), f"{path}: {message}")


def test_check_data_on_a_billion_laughs_question_file_says_so_at_once(c, dataset):
    """A real process: check-data names the file in one line and exits 1, in seconds."""
    root = c.tmp / "laughs-data"
    for folder in D.LAYOUT:
        (root / folder).mkdir(parents=True)
        for f in (dataset.root / folder).iterdir():
            (root / folder / f.name).symlink_to(f)
    bad = root / "question_ambiguous" / "0000.npz"
    bad.unlink()
    bad.write_bytes(_question_npz(c, "laughs.npz", _laughs(64, 2)).read_bytes())
    r = run_cli("check-data", str(root), timeout=120)
    assert r.returncode == 1 and "Traceback" not in r.stderr
    assert f"error: {bad}: refused (nests deeper than 8 levels)\n" in r.stderr


# ------------------------------------------------------------------ image files: as a viewer shows them, or refused
@pytest.mark.parametrize("orientation", range(2, 9))
def test_read_image_applies_the_exif_orientation(c, orientation):
    im = D.read_image(_exif_jpeg(c, orientation))
    assert im.shape == c.image.shape
    assert np.abs(im.astype(int) - c.image).mean() < 1  # image 15 upright (quality 100)


def test_a_turned_photo_gives_the_block_a_viewer_sees(c, dataset):
    """The filer's case: "pick up the block at the bottom" on image 15 stored turned left
    with EXIF orientation 6 picks the bottom (blue) block, as on the original."""
    assert c.command == "pick up the block at the bottom"
    out = c.predict(_exif_jpeg(c, 6), c.command)
    blue = next(b for b in dataset.blocks(15) if b.colour == "blue")
    assert heatmaps.is_success(out["x"], out["y"], blue.x, blue.y)


def _scan_flipped(c):
    """Image 15 with 40 bytes in the middle of its scan data inverted, its end marker kept."""
    raw = bytearray(Path(c.path15).read_bytes())
    for k in range(2000, 2040):
        raw[k] ^= 0x5A
    assert raw.endswith(b"\xff\xd9") and raw.index(b"\xff\xda") < 2000
    (c.tmp / "bitrot.jpg").write_bytes(bytes(raw))
    return c.tmp / "bitrot.jpg"


def _png_declaring(c, width, height):
    """A PNG whose header declares width x height RGB pixels (and one tiny IDAT)."""
    def chunk(kind, body):
        return (len(body).to_bytes(4, "big") + kind + body
                + zlib.crc32(kind + body).to_bytes(4, "big"))
    ihdr = width.to_bytes(4, "big") + height.to_bytes(4, "big") + bytes([8, 2, 0, 0, 0])
    data = (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr)
            + chunk(b"IDAT", zlib.compress(bytes(1 + 3 * width))) + chunk(b"IEND", b""))
    path = c.tmp / f"declares{width}x{height}.png"
    path.write_bytes(data)
    return path


def _jpeg_declaring(c, width, height):
    """Image 15 whose frame header declares width x height pixels."""
    raw = bytearray(Path(c.path15).read_bytes())
    sof = raw.index(b"\xff\xc0")
    raw[sof + 5: sof + 9] = height.to_bytes(2, "big") + width.to_bytes(2, "big")
    path = c.tmp / f"declares{width}x{height}.jpg"
    path.write_bytes(bytes(raw))
    return path


IMAGE_FILES = [
    # id, the bad file, what the one-line DataError says after its path
    row("bit rot in the JPEG scan, end marker intact", _scan_flipped,
        "corrupt JPEG data (its blocks' data ends early, at byte 5955 in scan 1), not a readable image"),
    row("PNG declaring 30000 x 30000", lambda c: _png_declaring(c, 30000, 30000),
        "PNG of 30000 x 30000 = 900,000,000 pixels, more than the 50,000,000 an image may have; "
        "not decoded"),
    row("JPEG declaring 40000 x 40000", lambda c: _jpeg_declaring(c, 40000, 40000),
        "JPEG of 40000 x 40000 = 1,600,000,000 pixels, more than the 50,000,000"),
    row("GIF (a format not read)", lambda c: _write(c, "one.gif", b"GIF89a" + bytes(20)),
        "not a readable image (not a JPEG, PNG, BMP or WebP file)"),
]


def _write(c, name, data):
    (c.tmp / name).write_bytes(data)
    return c.tmp / name


@pytest.mark.parametrize("make, message", IMAGE_FILES)
def test_bad_image_file_is_refused_in_one_line_before_decoding(c, make, message):
    path = make(c)
    t0 = time.monotonic()
    with pytest.raises(D.DataError) as e:
        c.predict(str(path), c.command)
    assert time.monotonic() - t0 < 5
    assert_one_line_error(str(e.value), f"{path}: {message}")


def test_cli_subprocess_corrupt_jpeg_prints_one_line_and_no_libjpeg_warning(c):
    """A real process: the corrupt file's line is named, the earlier line kept, and nothing
    but the one error line reaches stderr (libjpeg never sees the file)."""
    cases, out = c.tmp / "IN_rot.jsonl", c.tmp / "OUT_rot.jsonl"
    cases.write_text(_case(c) + "\n" + _case(c, str(_scan_flipped(c))) + "\n")
    r = run_cli("predict", "--cases", str(cases), "--out", str(out), "--samples", "2")
    assert r.returncode == 2
    assert_cli_error(r.stderr, "IN_rot.jsonl:2", "bitrot.jpg: corrupt JPEG data")
    assert [json.loads(x) for x in (c.tmp / "OUT_rot.jsonl.partial").read_text().splitlines()] == [c.ref]


# ------------------------------------------------------------------ check-data reads the content, and the digests
def _dataset_copy(c, name):
    """A dataset folder of links to the real files (a file to change is replaced, not edited)."""
    root = c.tmp / name
    for folder in D.LAYOUT:
        (root / folder).mkdir(parents=True)
        for f in (c.root / folder).iterdir():
            (root / folder / f.name).symlink_to(f)
    return root


def _replace(root, rel, data: bytes):
    (root / rel).unlink()
    (root / rel).write_bytes(data)


def _first_line_fields(c, root, rel, sep, **fields):
    """``rel`` with some fields of its first line replaced ({index: text})."""
    lines = (c.root / rel).read_text().splitlines()
    parts = lines[0].split(sep, 2 if sep == " " else 4)
    for k, text in fields.items():
        parts[int(k[1:])] = text
    _replace(root, rel, (sep.join(parts) + "\n" + "\n".join(lines[1:]) + "\n").encode())


CHECK_DATA = [
    # id, the change, what check-data names (one line), whether the content check alone finds it
    row("image 15 replaced by image 19",
        lambda c, root: _replace(root, "train_img/0015.jpg", (c.root / "train_img/0019.jpg").read_bytes()),
        "train_img/0015.jpg: sha256 ", "differs from the committed", False),
    row("a command at (nan, inf)", lambda c, root: _first_line_fields(c, root, "train_script/0015.txt", " ", f0="nan", f1="inf"),
        "train_script/0015.txt:1: coordinates (nan, inf) are not finite numbers", "", True),
    row("a command at (99999, -5)",
        lambda c, root: _first_line_fields(c, root, "train_script/0015.txt", " ", f0="99999", f1="-5"),
        "train_script/0015.txt:1: coordinates (99999, -5) lie outside the 250 x 250 image", "", True),
    row("a simulator case of colour magenta",
        lambda c, root: _first_line_fields(c, root, "test_simulator/0015.txt", ",", f3="magenta"),
        "test_simulator/0015.txt:1: unknown colour 'magenta' (expected one of red, yellow, green, "
        "blue, purple)", "", True),
    row("a simulator case at position 'nowhere'",
        lambda c, root: _first_line_fields(c, root, "test_simulator/0015.txt", ",", f4="nowhere"),
        "test_simulator/0015.txt:1: unknown position 'nowhere'", "", True),
]


@pytest.mark.slow
@pytest.mark.parametrize("change, message, more, by_content", CHECK_DATA)
def test_check_data_names_a_changed_file(c, capsys, change, message, more, by_content):
    root = _dataset_copy(c, f"changed{len(list(c.tmp.glob('changed*')))}")
    change(c, root)
    assert cli.main(["check-data", str(root)]) == 1
    err = capsys.readouterr().err.splitlines()
    named = [line for line in err if message in line]
    assert len(named) == 1 and more in named[0] and named[0].startswith(f"error: {root}/")
    assert all(line.startswith("error: ") for line in err)
    found = [p for p in check_data(root, digests=False) if message in p]
    assert len(found) == (1 if by_content else 0)
    if by_content:  # what the demo and every lesson load: refused, not listed
        with pytest.raises(D.DataError) as e:
            D.load_dataset(root)
        assert_one_line_error(str(e.value), message)


def test_check_data_of_the_real_dataset_checks_every_digest(c, capsys):
    assert cli.main(["check-data", str(c.root)]) == 0
    assert capsys.readouterr().out.strip().endswith("23 test_simulator, every sha256 as committed)")
    assert len(D.dataset_digests()) == sum(n for _suffix, n in D.LAYOUT.values())


# ------------------------------------------------------------------ the weights' manifest: checked, one line naming it
def _weights_dir(c, name, edit=None, text=None):
    """A weights folder: the shipped t2p.pt (linked) and its manifest, edited."""
    from it2p_lite import weights
    d = c.tmp / name
    d.mkdir()
    (d / "t2p.pt").symlink_to(weights.WEIGHTS_DIR / "t2p.pt")
    manifest = json.loads((weights.WEIGHTS_DIR / "manifest.json").read_text())
    if edit:
        edit(manifest["t2p"])
    (d / "manifest.json").write_text(text(json.dumps(manifest, indent=1)) if text else json.dumps(manifest))
    return d


def _set_model_config(key, value):
    return lambda entry: entry["model_config"].__setitem__(key, value)


WEIGHT_MANIFESTS = [
    # id, the weights folder, what the one-line WeightsError says after the manifest's path
    row("model_config.channels 48", lambda c: _weights_dir(c, "w48", _set_model_config("channels", 48)),
        ("t2p.model_config is not the one its weights were shipped with (its sha256 differs from "
         "model_config_sha256): edited by hand?",)),
    row("model_config.dropout 0.9", lambda c: _weights_dir(c, "w09", _set_model_config("dropout", 0.9)),
        ("t2p.model_config is not the one its weights were shipped with",)),
    row("an unknown key in model_config", lambda c: _weights_dir(c, "wkey", _set_model_config("width", 3)),
        ("t2p.model_config: unknown key 'width' (known: input_size, heatmap_size, channels, depth, "
         "lstm_hidden, dropout, film)",)),
    row('model_config.dropout "high"', lambda c: _weights_dir(c, "whigh", _set_model_config("dropout", "high")),
        ("t2p.model_config.dropout must be a number in [0, 1), got 'high'",)),
    row("model_config.channels 32.5", lambda c: _weights_dir(c, "w325", _set_model_config("channels", 32.5)),
        ("t2p.model_config.channels must be a whole number of at least 1, got 32.5",)),
    row("model_config without its digest",
        lambda c: _weights_dir(c, "wnodigest", lambda e: e.pop("model_config_sha256")),
        ("t2p: no model_config_sha256 beside its model_config",)),
    row("the manifest cut in half", lambda c: _weights_dir(c, "whalf", text=lambda t: t[: len(t) // 2]),
        ("not valid JSON (", "); truncated or edited by hand?")),
]


@pytest.mark.parametrize("make, message", WEIGHT_MANIFESTS)
def test_bad_weights_manifest_gives_one_line_error_naming_it_and_the_key(c, make, message):
    from it2p_lite import weights
    d = make(c)
    with pytest.raises(weights.WeightsError) as e:
        weights.load_t2p(directory=d)
    assert_one_line_error(str(e.value), f"{d / 'manifest.json'}: {message[0]}", *message[1:])


def test_the_shipped_manifest_records_each_model_config_digest():
    from it2p_lite import weights
    for name, entry in weights.manifest().items():
        assert entry["model_config_sha256"] == weights.model_config_digest(entry["model_config"])
