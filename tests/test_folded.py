"""F_T's top-down path folded for inference (``fast.folded``): the same function as
``Text2Pickup.decode`` with masks, in float32 to rounding and in bfloat16 close enough that
the mean map's argmax does not move; the robot's samples through it."""
import pytest
import torch

from it2p_lite.hourglass import ModelConfig, Text2Pickup
from it2p_lite.fast.folded import FoldedDecoder, folded_decoder
from it2p_lite.fast.robot import FastRobot
from it2p_lite.language import CommandBank
from it2p_lite.uncertainty import dropout_masks, mc_dropout_heatmaps
from it2p_lite.weights import load_t2p

COMMANDS = ["pick up the left yellow block", "pick up the upper block", "pick up the red block"]


def random_net(film: bool, channels: int = 8, seed: int = 0) -> Text2Pickup:
    """A small F_T with random weights and batch-norm statistics (so that folding them shows)."""
    torch.manual_seed(seed)
    net = Text2Pickup(ModelConfig(channels=channels, film=film))
    for m in net.modules():
        if isinstance(m, torch.nn.BatchNorm2d):
            m.running_mean.uniform_(-0.5, 0.5)
            m.running_var.uniform_(0.5, 2.0)
            m.weight.data.uniform_(0.5, 1.5)
            m.bias.data.uniform_(-0.3, 0.3)
    return net.eval()


def rows_and_masks(net, samples: int = 7):
    """h rows as ``FastRobot.sample_heats`` lays them out: the MC samples of two commands, then
    single rows without dropout; the masks to match."""
    w, n = CommandBank().batch(COMMANDS)
    h = net.encoder(w, n)
    rows = torch.cat([h[0:1].expand(samples, -1), h[1:2].expand(samples, -1), h[1:3]])
    drawn = dropout_masks(net, samples, seed=3)
    ones = torch.ones(2, net.config.channels, 1, 1)
    masks = [torch.cat([m, m, ones]) for m in drawn]
    return rows, masks


@pytest.mark.parametrize("film", [True, False])
@torch.no_grad()
def test_float32_is_decode_to_rounding(film):
    net = random_net(film)
    feats = net.encode_image(torch.rand(1, 3, 64, 64))
    h, masks = rows_and_masks(net)
    want = net.decode(feats, h, masks=masks)
    got = FoldedDecoder(net)(feats, h, masks)
    assert got.shape == want.shape and got.dtype == torch.float32
    assert torch.allclose(got, want, atol=1e-5, rtol=1e-5), float((got - want).abs().max())
    one = FoldedDecoder(net)(feats, h[:1], [m[:1] for m in masks])  # a single row
    assert torch.allclose(one, want[:1], atol=1e-5, rtol=1e-5)


@torch.no_grad()
def test_bfloat16_keeps_the_shipped_networks_maps():
    net = load_t2p().eval()
    g = torch.Generator().manual_seed(1)
    feats = net.encode_image(torch.rand(1, 3, 64, 64, generator=g))
    h, masks = rows_and_masks(net, samples=25)
    want = net.decode(feats, h, masks=masks)
    got = FoldedDecoder(net, torch.bfloat16)(feats, h, masks)
    assert got.dtype == torch.float32
    err = float((got - want).abs().max())
    assert err < 0.05 * float(want.abs().max()), err  # bfloat16 has 8 bits of mantissa
    assert err > 0  # it did run in bfloat16
    for a, b in ((0, 25), (25, 50)):
        assert int(got[a:b].mean(0).argmax()) == int(want[a:b].mean(0).argmax())


@torch.no_grad()
def test_the_robot_draws_the_same_samples_through_it():
    net = load_t2p()
    g = torch.Generator().manual_seed(2)
    im = (torch.rand(90, 120, 3, generator=g) * 255).to(torch.uint8).numpy()
    plain, folded = FastRobot(net, samples=20), FastRobot(net, samples=20, decoder=folded_decoder(net, "float32"))
    for r in (plain, folded):
        r.look(im)
    a, b = plain.sample_heat(COMMANDS[0]), folded.sample_heat(COMMANDS[0])
    assert torch.allclose(a, b, atol=1e-5)
    assert torch.allclose(plain.augmented_maps(COMMANDS[0]), folded.augmented_maps(COMMANDS[0]), atol=1e-5)
    assert torch.allclose(plain.canonical_maps(), folded.canonical_maps(), atol=1e-5)


@torch.no_grad()
def test_bfloat16_robot_keeps_the_extended_maps_in_float32_and_redoes_close_calls():
    net = load_t2p()
    g = torch.Generator().manual_seed(3)
    im = (torch.rand(90, 120, 3, generator=g) * 255).to(torch.uint8).numpy()

    class Never:  # an early-stop rule that sends every command back for all T samples
        first = 5

        def __call__(self, *args):
            return False

    plain, fast = FastRobot(net, samples=20), FastRobot(net, samples=20, early_stop=Never(), decoder=folded_decoder(net, "bfloat16"))
    assert fast.decoder.dtype == torch.bfloat16 and fast.exact_decoder.dtype == torch.float32
    for r in (plain, fast):
        r.look(im)
    m_p, m_u = fast.heatmaps(COMMANDS[0])  # sent back: all 20 samples again, in float32
    want = mc_dropout_heatmaps(net, plain.image_tensor(64), *plain.words(COMMANDS[0]), 20, seed=0)
    assert fast.samples_used == 20
    assert torch.allclose(m_p, want[0], atol=1e-5) and torch.allclose(m_u, want[1], atol=1e-5)
    assert torch.allclose(fast.augmented_maps(COMMANDS[0]), plain.augmented_maps(COMMANDS[0]), atol=1e-5)
    fast.prepare([COMMANDS[1]])  # the batched path too
    m_p, m_u = fast.heatmaps(COMMANDS[1])
    want = mc_dropout_heatmaps(net, plain.image_tensor(64), *plain.words(COMMANDS[1]), 20, seed=0)
    assert torch.allclose(m_p, want[0], atol=1e-5)


def test_bad_choices_get_one_line():
    with pytest.raises(ValueError, match="the precision must be 'float32' or 'bfloat16', not 'half'"):
        folded_decoder(random_net(True), "half")
    with pytest.raises(ValueError, match="dtype must be float32 or bfloat16"):
        FoldedDecoder(random_net(True), torch.float16)


@torch.no_grad()
def test_the_one_call_convolution_and_its_fallback_agree(monkeypatch):
    from it2p_lite.fast import folded
    g = torch.Generator().manual_seed(4)
    cl = torch.channels_last
    x = torch.randn(6, 32, 8, 8, generator=g).to(torch.bfloat16).contiguous(memory_format=cl)
    other = torch.randn(1, 32, 8, 8, generator=g).to(torch.bfloat16).contiguous(memory_format=cl)
    w = (0.1 * torch.randn(32, 32, 3, 3, generator=g)).to(torch.bfloat16).contiguous(memory_format=cl)
    got = folded._conv_add(x, other.expand(6, -1, -1, -1), w, 1, relu=True)
    monkeypatch.setattr(folded, "_FUSED_CONV", None)
    plain = folded._conv_add(x, other.expand(6, -1, -1, -1), w, 1, relu=True)
    want = (torch.nn.functional.conv2d(x.float(), w.float(), padding=1) + other.float()).clamp_min(0)
    assert (plain.float() - want).abs().max() < 0.05 and (got.float() - want).abs().max() < 0.05
    assert float(got.float().min()) >= 0
