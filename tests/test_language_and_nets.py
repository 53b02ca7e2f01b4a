import pytest
import torch
import torch.nn.functional as F

from it2p_lite import language as L
from it2p_lite.hourglass import LITE, Text2Pickup, upsample2x
from it2p_lite.lstm import LSTMEncoder, gate_activations, lstm_cell
from it2p_lite.uncertainty import mc_dropout_heatmaps, mean_and_std, ucb_map


def test_tokenize_and_unknown_words():
    assert L.tokenize("Pick up the RED block!") == ["pick", "up", "the", "red", "block"]
    vecs, unknown = L.embed_command("pick up the qwzxvbk block")
    assert vecs.shape == (4, 50) and unknown == ["qwzxvbk"]
    with pytest.raises(ValueError, match="no words"):
        L.embed_command("   ")
    with pytest.raises(ValueError, match="vocabulary"):
        L.embed_command("qwzxvbk zzqxjv")


def test_glove_neighbours_make_sense():
    near = [w for w, _ in L.glove().nearest("red", k=10)]
    assert {"yellow", "blue"} & set(near)


def test_mirror_command_swaps_position_words():
    assert L.mirror_command("pick up the upper left block", True, False) == "pick up the upper right block"
    assert L.mirror_command("pick up the leftmost block at the top", True, True) == \
        "pick up the rightmost block at the bottom"


def test_hand_lstm_cell_matches_torch():
    torch.manual_seed(0)
    enc = LSTMEncoder(50, 16)
    x = torch.randn(3, 7, 50)
    lengths = torch.tensor([7, 4, 1])
    lstm = enc.lstm
    out = []
    for b in range(3):
        h = c = torch.zeros(16)
        for t in range(int(lengths[b])):
            h, c = lstm_cell(x[b, t], h, c, lstm.weight_ih_l0, lstm.weight_hh_l0,
                             lstm.bias_ih_l0, lstm.bias_hh_l0)
        out.append(h)
    assert torch.allclose(enc(x, lengths), torch.stack(out), atol=1e-5)


def test_upsample_is_nearest():
    x = torch.randn(2, 3, 4, 5)
    assert torch.equal(upsample2x(x), F.interpolate(x, scale_factor=2, mode="nearest"))
    cl = x.contiguous(memory_format=torch.channels_last)
    y = upsample2x(cl)
    assert torch.equal(y, F.interpolate(x, scale_factor=2, mode="nearest"))
    assert y.is_contiguous(memory_format=torch.channels_last)


def test_text2pickup_shapes_and_shared_encoder():
    torch.manual_seed(0)
    m = Text2Pickup(LITE).eval()
    im = torch.rand(2, 3, 64, 64)
    w, n = torch.randn(3, 5, 50), torch.tensor([5, 3, 2])
    idx = torch.tensor([0, 1, 1])
    with torch.no_grad():
        out = m(im, w, n, idx)
        one = m(im[1:2], w[1:2], n[1:2])
    assert out.shape == (3, 64, 64)
    assert torch.allclose(out[1], one[0], atol=1e-5)


def test_mc_dropout_equations():
    s = torch.randn(100, 4, 4)
    m_p, m_u = mean_and_std(s)
    assert torch.allclose(m_p, s.mean(0), atol=1e-6)
    assert torch.allclose(m_u, s.std(0, unbiased=False), atol=1e-4)
    assert torch.allclose(ucb_map(m_p, m_u), m_p + 2 * m_u)


def test_mc_dropout_heatmaps_seeded():
    torch.manual_seed(0)
    m = Text2Pickup(LITE)
    im, w, n = torch.rand(1, 3, 64, 64), torch.randn(1, 5, 50), torch.tensor([5])
    a = mc_dropout_heatmaps(m, im, w, n, 10, seed=3)
    b = mc_dropout_heatmaps(m, im, w, n, 10, seed=3)
    assert torch.equal(a[0], b[0]) and (a[1] > 0).any()
    with pytest.raises(ValueError):
        mc_dropout_heatmaps(m, im, w, n, 0)


def test_paper_configuration_builds_at_the_papers_size():
    from it2p_lite.hourglass import PAPER, count_parameters
    m = Text2Pickup(PAPER).eval()
    assert (PAPER.input_size, PAPER.channels, PAPER.depth, PAPER.heatmap_size) == (256, 256, 4, 64)
    assert count_parameters(m) > 10 * count_parameters(Text2Pickup(LITE))
    with torch.no_grad():
        out = m(torch.rand(1, 3, 256, 256), torch.randn(2, 4, 50), torch.tensor([4, 2]),
                torch.tensor([0, 0]))
    assert out.shape == (2, 64, 64)


def test_gate_activations_replay_torch_lstm_word_by_word():
    torch.manual_seed(0)
    lstm = torch.nn.LSTM(5, 4, batch_first=True)
    x = torch.randn(6, 5)
    g = gate_activations(lstm, x)
    with torch.no_grad():
        out, (_, c) = lstm(x[None])
    assert torch.allclose(g["hidden"], out[0], atol=1e-6) and torch.allclose(g["cell"][-1], c[0, 0], atol=1e-6)
    for name in ("input", "forget", "output"):
        assert g[name].shape == (6, 4) and bool(((g[name] > 0) & (g[name] < 1)).all())


@pytest.mark.slow
def test_training_brightness_is_the_training_images_and_lighting_is_restored(dataset):
    import numpy as np
    from it2p_lite import table
    from it2p_lite.hourglass import TRAINING_BRIGHTNESS, within_training_lighting
    from it2p_lite.weights import load_t2p
    means = [float(dataset.image(i).mean()) for i in dataset.train_ids]
    lo, hi = TRAINING_BRIGHTNESS
    assert lo <= min(means) < lo + 0.1 and hi - 0.1 < max(means) <= hi
    for i in list(dataset.test_ids) + list(dataset.train_ids)[::50]:   # the dataset: unchanged
        assert within_training_lighting(dataset.image(i)) is not None
        assert np.array_equal(within_training_lighting(dataset.image(i)), dataset.image(i))
    dark = (dataset.image(15) * 0.5).astype(np.uint8)
    assert abs(within_training_lighting(dark).mean() - lo) < 0.5
    assert not within_training_lighting(np.zeros((4, 4, 3), np.uint8)).any()
    commands = dataset.test_commands()[::4]
    rows = table.lighting_rows(dataset, load_t2p(), commands=commands)
    assert [r.cases for r in rows] == ["brightness x0.6", "brightness x1.4"]
    assert all(r.accuracy >= 98.5 for r in rows), [r.accuracy for r in rows]
