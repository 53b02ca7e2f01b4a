"""The graders of lessons 03-04 pass on the reference answers and fail on planted errors."""
import numpy as np
import pytest
import torch
import torch.nn.functional as F

from it2p_lite import heatmaps
from it2p_lite import language as L
from it2p_lite.graders import lesson03, lesson04
from it2p_lite.hourglass import upsample2x
from it2p_lite.uncertainty import mean_and_std, ucb_map

from helpers import notebook_answer


# ---- lesson 03
def test_upsample2x_passes_on_reference(passes):
    passes(lesson03.check_upsample2x, notebook_answer("03", "my_upsample2x"))


def test_upsample2x_refuses_interpolate_which_the_exercise_forbids():
    for mode in ("nearest", "bilinear"):
        with pytest.raises(AssertionError, match="torch.nn.functional.interpolate"):
            lesson03.check_upsample2x(lambda x: F.interpolate(x, scale_factor=2, mode=mode))
    with pytest.raises(AssertionError, match="torch.nn.functional.interpolate"):
        lesson03.check_upsample2x(torch.nn.Upsample(scale_factor=2))


def _bilinear2x(x):
    """Bilinear 2x upsampling (align_corners=False) written out: each output is 3/4 of its
    own cell and 1/4 of the neighbour on its side, along each axis, the edges clamped."""
    def along(t, dim):
        n = t.size(dim)
        before = torch.cat([t.narrow(dim, 0, 1), t.narrow(dim, 0, n - 1)], dim)
        after = torch.cat([t.narrow(dim, 1, n - 1), t.narrow(dim, n - 1, 1)], dim)
        return torch.stack([0.75 * t + 0.25 * before, 0.75 * t + 0.25 * after], dim + 1).flatten(dim, dim + 1)
    return along(along(x, 2), 3)


def test_upsample2x_fails_with_bilinear():
    x = torch.randn(2, 3, 4, 5)
    assert torch.allclose(_bilinear2x(x), F.interpolate(x, scale_factor=2, mode="bilinear"), atol=1e-6)
    with pytest.raises(AssertionError, match="bilinear"):
        lesson03.check_upsample2x(_bilinear2x)


def test_upsample2x_fails_with_tiling():
    with pytest.raises(AssertionError, match="repeat_interleave"):
        lesson03.check_upsample2x(lambda x: x.repeat(1, 1, 2, 2))


def _reference_loss(pred, xs, ys):
    return F.mse_loss(pred, torch.from_numpy(heatmaps.gaussian_heatmap(np.array(xs), np.array(ys))))


def test_heatmap_loss_passes_on_reference(passes):
    passes(lesson03.check_heatmap_loss, _reference_loss)


def test_heatmap_loss_fails_with_sum():
    def summed(pred, xs, ys):
        return ((pred - torch.from_numpy(heatmaps.gaussian_heatmap(np.array(xs), np.array(ys)))) ** 2).sum()
    with pytest.raises(AssertionError, match="sum"):
        lesson03.check_heatmap_loss(summed)


def test_heatmap_loss_fails_with_x_and_y_swapped():
    with pytest.raises(AssertionError, match="swapped"):
        lesson03.check_heatmap_loss(lambda pred, xs, ys: _reference_loss(pred, ys, xs))


def test_heatmap_loss_fails_without_gradient():
    with pytest.raises(AssertionError, match="gradient"):
        lesson03.check_heatmap_loss(lambda pred, xs, ys: _reference_loss(pred.detach(), xs, ys))


def _reference_mirror(command, x, y, hflip, vflip):
    text = L.mirror_command(command, hflip, vflip) if (hflip or vflip) else command
    return text, 249 - x if hflip else x, 249 - y if vflip else y


def test_mirror_example_passes_on_reference(passes):
    passes(lesson03.check_mirror_example, _reference_mirror)


def test_mirror_example_fails_with_250_minus_x():
    def off_by_one(command, x, y, hflip, vflip):
        text, _, _ = _reference_mirror(command, x, y, hflip, vflip)
        return text, 250 - x if hflip else x, 250 - y if vflip else y
    with pytest.raises(AssertionError, match="off by one"):
        lesson03.check_mirror_example(off_by_one)


def test_mirror_example_fails_when_words_stay():
    def words_stay(command, x, y, hflip, vflip):
        return (command,) + _reference_mirror(command, x, y, hflip, vflip)[1:]
    with pytest.raises(AssertionError, match="mirror_command"):
        lesson03.check_mirror_example(words_stay)


def test_mirror_example_fails_with_axes_mixed_up():
    def mixed(command, x, y, hflip, vflip):
        return _reference_mirror(command, x, y, vflip, hflip)
    with pytest.raises(AssertionError):
        lesson03.check_mirror_example(mixed)


# ---- lesson 04
def test_mean_and_std_passes_on_reference(passes):
    passes(lesson04.check_mean_and_std, notebook_answer("04", "my_mean_and_std"))


def test_mean_and_std_passes_with_torch_std(passes):
    passes(lesson04.check_mean_and_std, lambda s: (s.mean(0), s.std(0, unbiased=False)))


def test_mean_and_std_fails_with_unbiased_std():
    def unbiased(s):
        return s.mean(0), s.std(0, unbiased=True) if s.shape[0] > 1 else torch.zeros(s.shape[1:])
    with pytest.raises(AssertionError, match="unbiased"):
        lesson04.check_mean_and_std(unbiased)


def test_mean_and_std_fails_with_torch_default_std():
    with pytest.raises(AssertionError, match="unbiased"):
        lesson04.check_mean_and_std(lambda s: (s.mean(0), s.std(0)))


def test_mean_and_std_fails_without_clamp():
    def no_clamp(s):
        m = s.mean(0)
        return m, ((s * s).mean(0) - m * m).sqrt()
    with pytest.raises(AssertionError, match="clamp"):
        lesson04.check_mean_and_std(no_clamp)


def test_mean_and_std_fails_with_variance():
    def variance(s):
        m = s.mean(0)
        return m, ((s - m) ** 2).mean(0)
    with pytest.raises(AssertionError, match="variance"):
        lesson04.check_mean_and_std(variance)


def test_ucb_map_passes_on_reference(passes):
    passes(lesson04.check_ucb_map, notebook_answer("04", "my_ucb_map"))


def test_ucb_map_fails_with_beta_on_m_p():
    with pytest.raises(AssertionError, match="scales M_p"):
        lesson04.check_ucb_map(lambda m_p, m_u, beta=2.0: beta * m_p + m_u)


def test_ucb_map_fails_with_wrong_default():
    with pytest.raises(AssertionError, match="default beta"):
        lesson04.check_ucb_map(lambda m_p, m_u, beta=1.0: m_p + beta * m_u)


def _reference_rate(preds, targets):
    hits = [np.hypot(px - x, py - y) * 256 / 250 < 20 for (px, py), (x, y) in zip(preds, targets)]
    return 100.0 * sum(hits) / len(hits)


def test_success_rate_passes_on_reference(passes):
    passes(lesson04.check_success_rate, _reference_rate)


def test_success_rate_fails_with_20px_at_250():
    def loose(preds, targets):
        d = np.hypot(*(np.array(preds) - np.array(targets)).T)
        return 100.0 * float(np.mean(d < 20.0))
    with pytest.raises(AssertionError, match="19.53"):
        lesson04.check_success_rate(loose)


def test_success_rate_fails_with_fraction():
    with pytest.raises(AssertionError, match="fraction"):
        lesson04.check_success_rate(lambda p, t: _reference_rate(p, t) / 100)


@pytest.mark.parametrize("check, shortcut, name", [
    (lesson03.check_upsample2x, upsample2x, "hourglass.upsample2x"),
    (lesson04.check_mean_and_std, lambda s: mean_and_std(s), "uncertainty.mean_and_std"),
    (lesson04.check_ucb_map, lambda m_p, m_u, beta=2.0: ucb_map(m_p, m_u, beta), "uncertainty.ucb_map"),
    (lesson04.check_success_rate,
     lambda preds, targets: 100.0 * np.mean([heatmaps.is_success(*p, *t) for p, t in zip(preds, targets)]),
     "heatmaps.is_success"),
])
def test_graders_of_lessons_03_04_refuse_the_packages_own(check, shortcut, name):
    with pytest.raises(AssertionError, match=f"package's {name}"):
        check(shortcut)
