"""Decoding image files: every kind of Huffman JPEG cv2 writes passes the scan check, and
every bit flip that makes libjpeg warn ("Corrupt JPEG data ...") is refused."""
import random
import subprocess
import sys

import cv2
import numpy as np
import pytest

from it2p_lite.infra import image_files

KINDS = [(prog, rst, samp, gray) for prog in (0, 1) for rst in (0, 2)
         for samp in (cv2.IMWRITE_JPEG_SAMPLING_FACTOR_420, cv2.IMWRITE_JPEG_SAMPLING_FACTOR_444,
                      cv2.IMWRITE_JPEG_SAMPLING_FACTOR_411) for gray in (False, True)]


def _jpeg(dataset, prog, rst, samp, gray, size=(333, 217)):
    im = cv2.resize(cv2.imread(str(dataset.image_path(15))), size)
    if gray:
        im = cv2.cvtColor(im, cv2.COLOR_BGR2GRAY)
    return cv2.imencode(".jpg", im, [cv2.IMWRITE_JPEG_PROGRESSIVE, prog, cv2.IMWRITE_JPEG_RST_INTERVAL, rst,
                                     cv2.IMWRITE_JPEG_SAMPLING_FACTOR, samp])[1].tobytes()


@pytest.mark.parametrize("prog, rst, samp, gray", KINDS)
def test_every_kind_of_jpeg_decodes_as_cv2_does(dataset, prog, rst, samp, gray):
    data = _jpeg(dataset, prog, rst, samp, gray)
    ours = image_files.decode(data)
    assert np.array_equal(ours, cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED))


_LIBJPEG = r"""
import os, sys, cv2, numpy as np
for path in sys.argv[1:]:
    os.write(2, b"@@\n")
    if cv2.imdecode(np.fromfile(path, np.uint8), cv2.IMREAD_COLOR) is None:
        os.write(2, b"failed\n")
"""


def test_every_bit_flip_libjpeg_warns_about_is_refused(dataset, tmp_path):
    rng = random.Random(0)
    files = []
    for kind in KINDS[::3]:
        data = _jpeg(dataset, *kind)
        scan = data.index(b"\xff\xda") + 20
        for _ in range(8):
            bad = bytearray(data)
            bad[rng.randrange(scan, len(data) - 2)] ^= 1 << rng.randrange(8)
            files.append(tmp_path / f"{len(files)}.jpg")
            files[-1].write_bytes(bytes(bad))
    err = subprocess.run([sys.executable, "-c", _LIBJPEG, *map(str, files)], capture_output=True,
                         text=True).stderr
    warned = [bool(part.strip()) for part in err.split("@@\n")[1:]]
    assert len(warned) == len(files) and sum(warned) >= 16  # (a single flip is often silent)
    for path, libjpeg_warns in zip(files, warned):
        if libjpeg_warns:
            with pytest.raises(image_files.ImageFileError, match="corrupt JPEG data"):
                image_files.decode(path.read_bytes())
