"""Lesson 03's core exercises (the residual module, the hourglass forward, the training loop):
the graders pass on the notebook's answers, fail on planted errors with their hints, and
refuse the package's own code."""
import pytest
import torch
import torch.nn.functional as F
from torch import nn

from it2p_lite import hourglass as H
from it2p_lite.graders import lesson03

from helpers import notebook_answer


def notebook_class(lesson, name):
    """The class ``name`` as the lesson's solution cell defines it (``notebook_answer`` finds
    functions only)."""
    import json
    from pathlib import Path
    nb = next(Path(__file__).resolve().parents[1].glob(f"notebooks/{lesson}_*.ipynb"))
    for cell in json.loads(nb.read_text())["cells"]:
        src = "".join(cell["source"])
        if cell["cell_type"] == "code" and f"class {name}(" in src and "### BEGIN SOLUTION" in src:
            space = {"torch": torch, "F": F, "nn": nn}
            exec(compile(src, f"{nb.name}:{name}", "exec"), space)  # noqa: S102 - our notebook
            return space[name]
    raise LookupError(f"no solution cell defines {name} in {nb.name}")


# ---- the residual module
class _Residual(nn.Module):
    """A residual module with one mistake switched in."""

    def __init__(self, cin, cout, mistake=None):
        super().__init__()
        self.mistake = mistake
        self.bn1, self.conv1 = nn.BatchNorm2d(cin), nn.Conv2d(cin, cout, 3, padding=1, bias=False)
        self.bn2, self.conv2 = nn.BatchNorm2d(cout), nn.Conv2d(cout, cout, 3, padding=1, bias=False)
        self.skip = nn.Identity() if cin == cout else nn.Conv2d(cin, cout, 1, bias=False)

    def forward(self, x):
        m = self.mistake
        if m == "relu first":
            y = self.conv2(self.bn2(F.relu(self.conv1(self.bn1(F.relu(x))))))
        else:
            y = self.conv2(F.relu(self.bn2(self.conv1(F.relu(self.bn1(x))))))
        if m == "no skip":
            return y
        if m == "relu after add":
            return F.relu(y + self.skip(x))
        return y + self.skip(x)


def test_residual_passes_on_reference(passes):
    passes(lesson03.check_residual, notebook_class("03", "MyResidual"))


@pytest.mark.parametrize("mistake, hint", [("no skip", "skip is missing"),
                                           ("relu first", "ReLU before batch norm"),
                                           ("relu after add", "ReLU after the addition")])
def test_residual_fails_with_a_planted_error(mistake, hint):
    with pytest.raises(AssertionError, match=hint):
        lesson03.check_residual(lambda cin, cout: _Residual(cin, cout, mistake))


def test_residual_fails_with_post_activation():
    class Post(_Residual):
        def forward(self, x):
            y = F.relu(self.bn1(self.conv1(x)))
            return F.relu(self.bn2(self.conv2(y))) + self.skip(x)
    # bn1 has cin channels, so only cin == cout runs: the first case
    with pytest.raises(AssertionError, match="post-activation"):
        lesson03.check_residual(Post)


def test_residual_fails_without_projection():
    class NoProjection(_Residual):
        def __init__(self, cin, cout):
            super().__init__(cin, cout)
            self.skip = nn.Identity()
    with pytest.raises(AssertionError, match=r"skip is nn.Conv2d\(cin, cout, 1"):
        lesson03.check_residual(NoProjection)


def test_residual_refuses_the_package():
    with pytest.raises(AssertionError, match="package's"):
        lesson03.check_residual(H.Residual)

    class Sub(H.Residual):
        pass
    with pytest.raises(AssertionError, match="package's"):
        lesson03.check_residual(Sub)

    class Wraps(_Residual):
        def forward(self, x):
            return H.Residual.forward(self, x)
    with pytest.raises(AssertionError, match="Residual.forward"):
        lesson03.check_residual(Wraps)


# ---- the hourglass forward
def test_hourglass_passes_on_reference(passes):
    passes(lesson03.check_hourglass, notebook_answer("03", "my_hourglass"))


@pytest.mark.parametrize("mistake, hint", [(dict(skip=False), "no skip branch"),
                                           (dict(view="columns"), "transposed"),
                                           (dict(first="map"), "after the features"),
                                           (dict(up="bilinear"), "bilinear"),
                                           (dict(film=False), "FiLM is missing"),
                                           (dict(fine=False), "finest skip")])
def test_hourglass_fails_with_a_planted_error(mistake, hint):
    def wrong(model, images, h):
        return lesson03._hourglass_variant(model, images, h, **mistake)
    with pytest.raises(AssertionError, match=hint):
        lesson03.check_hourglass(wrong)


def test_hourglass_fails_with_fusion_after_upsampling():
    def after(model, images, h):
        x = model.stem(images)
        feats = []
        for skip, down in zip(model.skips, model.downs):
            feats.append(skip(x))
            x = down(F.max_pool2d(x, 2))
        x, n = model.bottom(x), h.shape[0]
        for d in reversed(range(model.config.depth)):
            x = H.upsample2x(x)
            s = 2 * model.map_sizes[d]
            x = model.fuse[d](torch.cat([x, model.text_maps[d](h).view(n, 1, s, s)], 1))
        return x[:, 0]
    with pytest.raises(AssertionError, match="before the upsampling"):
        lesson03.check_hourglass(after)


def test_hourglass_refuses_the_package():
    with pytest.raises(AssertionError, match="package's hourglass.Text2Pickup"):
        lesson03.check_hourglass(lambda model, images, h: model.decode(model.encode_image(images), h))
    with pytest.raises(AssertionError, match="Text2Pickup.forward"):
        lesson03.check_hourglass(lambda model, images, h: model(images, torch.zeros(len(h), 1, 50),
                                                                torch.ones(len(h), dtype=torch.long)))
    with pytest.raises(AssertionError, match="encode_image"):
        lesson03.check_hourglass(lambda model, images, h: lesson03._hourglass_variant(model, images, h)
                                 + 0 * model.encode_image(images)[0].sum())


# ---- the training loop
@pytest.mark.slow
def test_training_loop_passes_on_reference_and_fills_the_run(dataset, passes):
    run = {}
    passes(lesson03.check_training_loop, notebook_answer("03", "train_t2p"), dataset, run)
    assert len(run["history"]) == 16 * (1 if lesson03.fast_mode() else 4)
    assert run["accuracy"] >= lesson03.ACCURACY_FLOOR


@pytest.mark.parametrize("mistake, hint", [(dict(reduce="sum"), "summed"),
                                           (dict(swap=True), "swapped"),
                                           (dict(zero_grad=False), "zero_grad"),
                                           (dict(once=False), "once, before the loop"),
                                           (dict(train_mode=False), "model.train")])
def test_training_loop_fails_with_a_planted_error(dataset, mistake, hint):
    def wrong(model, batches, lr):
        return lesson03._reference_training(model, batches, lr, **mistake)
    with pytest.raises(AssertionError, match=hint):
        lesson03.check_training_loop(wrong, dataset)


def test_training_loop_fails_without_a_step(dataset):
    def no_step(model, batches, lr):
        model.train()
        return [F.mse_loss(model(*b[:4]), torch.zeros(len(b[4]), 64, 64)).item() for b in batches]
    with pytest.raises(AssertionError, match="optimizer.step"):
        lesson03.check_training_loop(no_step, dataset)


def test_training_loop_fails_with_one_loss_too_few(dataset):
    def short(model, batches, lr):
        return lesson03._reference_training(model, batches, lr)[:-1]
    with pytest.raises(AssertionError, match="one loss per step"):
        lesson03.check_training_loop(short, dataset)


def test_residual_whose_forward_is_still_the_stub_gets_a_hint():
    class Stub(_Residual):
        def forward(self, x):
            raise NotImplementedError()
    with pytest.raises(AssertionError, match="Stub.forward is still the release's stub"):
        lesson03.check_residual(Stub)
