"""The graders of lessons 00-02 pass on the reference answers and fail on planted errors."""
import numpy as np
import pytest
import torch
from torch import nn

from it2p_lite import heatmaps
from it2p_lite.graders import lesson00, lesson01, lesson02
from it2p_lite.lstm import lstm_cell

from helpers import notebook_answer


def gaussian(x, y, size, variance=500.0):
    """A student's ground-truth heatmap, with the variance as a parameter."""
    c = (np.arange(size) + 0.5) * 250 / size - 0.5
    return np.exp(-((c[None, :] - x) ** 2 + (c[:, None] - y) ** 2) / (2 * variance))


# ---- lesson 00
def test_gaussian_heatmap_passes_on_reference(capsys):
    lesson00.check_gaussian_heatmap(notebook_answer("00", "my_gaussian_heatmap"))
    lesson00.check_gaussian_heatmap(gaussian)
    assert capsys.readouterr().out.startswith("passed: ")


def test_gaussian_heatmap_fails_with_wrong_variance():
    with pytest.raises(AssertionError, match="variance"):
        lesson00.check_gaussian_heatmap(lambda x, y, size: gaussian(x, y, size, variance=22.4))


def test_gaussian_heatmap_fails_with_x_and_y_swapped():
    with pytest.raises(AssertionError, match="mirrored"):
        lesson00.check_gaussian_heatmap(lambda x, y, size: gaussian(y, x, size))


@pytest.mark.parametrize("shortcut", [
    heatmaps.gaussian_heatmap,                                           # the package's function itself
    lambda x, y, size: heatmaps.gaussian_heatmap(x, y, size=size),       # a lambda around it
    lambda x, y, size: (lambda f: f(x, y, size))(heatmaps.gaussian_heatmap),  # passed along
])
def test_gaussian_heatmap_refuses_the_packages_own(shortcut):
    with pytest.raises(AssertionError, match="package's heatmaps.gaussian_heatmap"):
        lesson00.check_gaussian_heatmap(shortcut)


def test_a_shortcut_imported_under_another_name_is_refused(tmp_path, monkeypatch):
    (tmp_path / "student.py").write_text(
        "from it2p_lite.heatmaps import heatmap_argmax as where\n\n"
        "def my_heatmap_to_pixel(heatmap):\n    return where(heatmap)\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    from student import my_heatmap_to_pixel
    with pytest.raises(AssertionError, match="package's heatmaps.heatmap_argmax"):
        lesson00.check_heatmap_to_pixel(my_heatmap_to_pixel)


def test_heatmap_to_pixel_passes_on_reference(passes):
    passes(lesson00.check_heatmap_to_pixel, notebook_answer("00", "my_heatmap_to_pixel"))


def test_heatmap_to_pixel_fails_without_half_cell():
    def no_half_cell(m):
        r, c = np.unravel_index(np.argmax(m), m.shape)
        return c * 250 / m.shape[1], r * 250 / m.shape[0]
    with pytest.raises(AssertionError, match="half a cell"):
        lesson00.check_heatmap_to_pixel(no_half_cell)


def test_heatmap_to_pixel_fails_with_row_and_column_swapped():
    with pytest.raises(AssertionError, match="swapped"):
        lesson00.check_heatmap_to_pixel(lambda m: notebook_answer("00", "my_heatmap_to_pixel")(m)[::-1])


def test_is_success_passes_on_reference(capsys):
    lesson00.check_is_success(notebook_answer("00", "my_is_success"))
    assert "passed" in capsys.readouterr().out


def test_is_success_fails_with_20px_at_250():
    with pytest.raises(AssertionError, match="19.53"):
        lesson00.check_is_success(lambda px, py, x, y: np.hypot(px - x, py - y) < 20)


# ---- lesson 01
def test_tokenize_passes_on_reference(capsys):
    lesson01.check_tokenize(notebook_answer("01", "my_tokenize"))
    assert "passed" in capsys.readouterr().out


def test_tokenize_fails_on_plain_split():
    with pytest.raises(AssertionError):
        lesson01.check_tokenize(lambda c: c.lower().split())


def test_cosine_passes_on_reference(capsys):
    lesson01.check_cosine_similarity(lambda a, b: a @ b / (np.linalg.norm(a) * np.linalg.norm(b)))
    assert "passed" in capsys.readouterr().out


def test_cosine_fails_without_normalisation():
    with pytest.raises(AssertionError, match="dot product"):
        lesson01.check_cosine_similarity(lambda a, b: a @ b)


def _pca(x):
    xc = x - x.mean(0)
    _, _, vt = np.linalg.svd(xc, full_matrices=False)
    return xc @ vt[:2].T


def test_pca_passes_on_reference_and_sign_flips(capsys):
    lesson01.check_pca_2d(_pca)
    lesson01.check_pca_2d(lambda x: _pca(x) * np.array([-1.0, 1.0]))
    assert capsys.readouterr().out.count("passed") == 2


def test_pca_fails_without_centring():
    def uncentred(x):
        _, _, vt = np.linalg.svd(x, full_matrices=False)
        return x @ vt[:2].T
    with pytest.raises(AssertionError, match="centre"):
        lesson01.check_pca_2d(uncentred)


# ---- lesson 02
def test_lstm_cell_passes_on_reference(passes):
    passes(lesson02.check_lstm_cell, notebook_answer("02", "my_lstm_cell"))


def test_lstm_cell_fails_with_input_and_forget_swapped():
    def swapped(x, h, c, w_ih, w_hh, b_ih, b_hh):
        gates = x @ w_ih.T + b_ih + h @ w_hh.T + b_hh
        f, i, g, o = gates.chunk(4, dim=-1)
        c = torch.sigmoid(f) * c + torch.sigmoid(i) * torch.tanh(g)
        return torch.sigmoid(o) * torch.tanh(c), c
    with pytest.raises(AssertionError, match="c_t is wrong"):
        lesson02.check_lstm_cell(swapped)


def test_lstm_cell_fails_without_output_gate():
    def no_o(x, h, c, w_ih, w_hh, b_ih, b_hh):
        _, c = notebook_answer("02", "my_lstm_cell")(x, h, c, w_ih, w_hh, b_ih, b_hh)
        return torch.tanh(c), c
    with pytest.raises(AssertionError, match="h_t is wrong"):
        lesson02.check_lstm_cell(no_o)


def test_last_valid_state_passes_on_reference(capsys):
    lesson02.check_last_valid_state(lambda out, n: out[torch.arange(len(n)), n - 1])
    assert "passed" in capsys.readouterr().out


def test_last_valid_state_fails_on_last_padded_step():
    with pytest.raises(AssertionError, match="padded"):
        lesson02.check_last_valid_state(lambda out, n: out[:, -1])


def test_lstm_param_count_passes_on_reference(capsys):
    lesson02.check_lstm_param_count(lambda e, h: sum(p.numel() for p in nn.LSTM(e, h).parameters()))
    assert "passed" in capsys.readouterr().out


def test_lstm_param_count_fails_with_one_bias():
    with pytest.raises(AssertionError, match="two bias"):
        lesson02.check_lstm_param_count(lambda e, h: 4 * h * (e + h) + 4 * h)


def test_lstm_cell_refuses_the_packages_own():
    with pytest.raises(AssertionError, match="package's lstm.lstm_cell"):
        lesson02.check_lstm_cell(lambda *args: lstm_cell(*args))
