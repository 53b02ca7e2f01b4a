"""Lesson 04's core exercises (issue 12): the MC-dropout sampling loop and the baseline
network. Their graders pass on the notebook's reference answers, fail on planted errors with
the hint that names them, and refuse the package's own answer."""
import pytest
import torch
from helpers import notebook_answer
from torch import nn

from it2p_lite import baseline as B
from it2p_lite import uncertainty as U
from it2p_lite.graders import lesson04


# ---- the sampling loop of eq. (3)
def _samples(model, image, words, lengths, samples, seed, mc=True):
    model.eval()
    feats, h = model.encode_image(image), model.encoder(words, lengths)
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        return model.decode(feats, h.expand(samples, -1), mc=mc)


def test_mc_dropout_passes_on_reference(passes):
    passes(lesson04.check_mc_dropout_heatmaps, notebook_answer("04", "my_mc_dropout_heatmaps"))


def test_mc_dropout_passes_with_mean_and_std(passes):
    def with_eq_4_5(model, image, words, lengths, samples=100, seed=None):
        return U.mean_and_std(_samples(model, image, words, lengths, samples, seed))
    passes(lesson04.check_mc_dropout_heatmaps, with_eq_4_5)


def _features_per_pass(model, image, words, lengths, samples=100, seed=None):
    model.eval()
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        heat = torch.cat([model(image, words, lengths, mc=True) for _ in range(samples)])
    return heat.mean(0), heat.std(0, unbiased=False)


def _image_batch(model, image, words, lengths, samples=100, seed=None):
    model.eval()
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        heat = model(image.expand(samples, -1, -1, -1), words.expand(samples, -1, -1),
                     lengths.expand(samples), mc=True)
    return heat.mean(0), heat.std(0, unbiased=False)


def _decode_per_pass(model, image, words, lengths, samples=100, seed=None):
    model.eval()
    feats, h = model.encode_image(image), model.encoder(words, lengths)
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        heat = torch.cat([model.decode(feats, h, mc=True) for _ in range(samples)])
    return heat.mean(0), heat.std(0, unbiased=False)


def _dropout_off(model, image, words, lengths, samples=100, seed=None):
    heat = _samples(model, image, words, lengths, samples, seed, mc=False)
    return heat.mean(0), heat.std(0, unbiased=False)


def _unbiased(model, image, words, lengths, samples=100, seed=None):
    heat = _samples(model, image, words, lengths, samples, seed)
    return heat.mean(0), heat.std(0)


def _wrong_axis(model, image, words, lengths, samples=100, seed=None):
    heat = _samples(model, image, words, lengths, samples, seed)
    return heat.mean(1), heat.std(1, unbiased=False)


def _no_eval(model, image, words, lengths, samples=100, seed=None):
    feats, h = model.encode_image(image), model.encoder(words, lengths)
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        heat = model.decode(feats, h.expand(samples, -1), mc=True)
    return heat.mean(0), heat.std(0, unbiased=False)


def _global_seed(model, image, words, lengths, samples=100, seed=None):
    model.eval()
    feats, h = model.encode_image(image), model.encoder(words, lengths)
    torch.manual_seed(seed)
    heat = model.decode(feats, h.expand(samples, -1), mc=True)
    return heat.mean(0), heat.std(0, unbiased=False)


@pytest.mark.parametrize("wrong, message", [
    (_features_per_pass, "compute them once"),      # the cost error: F_T's bottom-up path T times
    (_image_batch, "compute them once"),            # ... or on T copies of the image
    (_decode_per_pass, "once on a batch"),
    (_dropout_off, "dropout is off"),
    (_unbiased, "unbiased std"),
    (_wrong_axis, "axis 0"),
    (_no_eval, r"model\.eval\(\)"),
    (_global_seed, "fork_rng"),
], ids=lambda v: getattr(v, "__name__", v))
def test_mc_dropout_fails_on_planted_errors(wrong, message):
    with pytest.raises(AssertionError, match=message):
        lesson04.check_mc_dropout_heatmaps(wrong)


def test_mc_dropout_refuses_the_package():
    for shortcut in (U.mc_dropout_heatmaps, lambda *a, **k: U.mc_dropout_heatmaps(*a, **k)):
        with pytest.raises(AssertionError, match="uncertainty.mc_dropout_heatmaps"):
            lesson04.check_mc_dropout_heatmaps(shortcut)


# ---- the baseline network
def _baseline(concat_image_first=True, sigmoid=True, relu=True, pools=3, detach=False):
    def build():
        class Net(nn.Module):
            def __init__(self):
                super().__init__()
                layers, cin = [], 3
                for k, f in enumerate((16, 32, 64)):
                    layers += [nn.Conv2d(cin, f, 3, padding=1), nn.ReLU(),
                               nn.MaxPool2d(2) if k < pools else nn.Identity()]
                    cin = f
                self.cnn = nn.Sequential(*layers)
                side = 64 >> pools
                act = nn.ReLU if relu else nn.Identity
                self.fc = nn.Sequential(nn.Linear(64 * side * side + 50, 256), act(),
                                        nn.Linear(256, 256), act(), nn.Linear(256, 2))

            def forward(self, images, summed_words):
                f = self.cnn(images).flatten(1)
                f = f.detach() if detach else f
                x = torch.cat([f, summed_words] if concat_image_first else [summed_words, f], 1)
                return torch.sigmoid(self.fc(x)) if sigmoid else self.fc(x)
        return Net()
    return build


def test_baseline_passes_on_reference(passes):
    passes(lesson04.check_baseline, notebook_answer("04", "build_baseline"))


@pytest.mark.parametrize("kw, message", [
    ({"concat_image_first": False}, "the image first"),
    ({"sigmoid": False}, "sigmoid"),
    ({"relu": False}, "ReLU follows"),
    ({"pools": 2}, "4146 inputs"),
    ({"detach": True}, "no gradient reaches cnn.0"),
], ids=lambda v: str(v) if isinstance(v, dict) else "")
def test_baseline_fails_on_planted_errors(kw, message):
    with pytest.raises(AssertionError, match=message):
        lesson04.check_baseline(_baseline(**kw))


def test_baseline_fails_with_other_names():
    def build():
        net = _baseline()()
        net.features = net.cnn
        del net.cnn
        return net
    with pytest.raises(AssertionError, match="parameter names"):
        lesson04.check_baseline(build)


def test_baseline_refuses_the_package():
    for shortcut in (B.Baseline, lambda: B.Baseline(), lambda: nn.Sequential(B.conv_pool_stack(3))):
        with pytest.raises(AssertionError, match="baseline.Baseline|baseline.conv_pool_stack"):
            lesson04.check_baseline(shortcut)
