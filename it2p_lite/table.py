"""The paper's table (Sec. IV-D, Fig. 7b): the baseline and Text2Pickup on the 994
unambiguous test commands and on the 265 ambiguous simulator cases with no question, and
the table's rows and layout (the interactive rows come from ``interaction.evaluation``).
``python -m it2p_lite reproduce`` prints it beside the paper's numbers and draws Fig. 7b.

Introduced in lesson 04 (``notebooks/04_uncertainty.ipynb``).
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from . import data as D
from . import heatmaps
from .baseline import summed_word_vectors
from .hourglass import images_to_tensor
from .language import CommandBank
from .reading import read_command
from .uncertainty import T_SAMPLES, mc_dropout_heatmaps

#: The paper's numbers (%): (system, case set) -> accuracy.
PAPER = {("baseline", "unambiguous"): 66.10, ("baseline", "ambiguous"): 5.66,
         ("t2p", "unambiguous"): 98.49, ("t2p", "ambiguous"): 45.66,
         ("it2p", "one question"): 88.68, ("it2p-grounded", "one question"): 88.68,
         ("it2p-combined", "one question"): 88.68}
NAMES = {"baseline": "Baseline (CNN + summed word vectors)", "t2p": "Text2Pickup (hourglass + LSTM)",
         "it2p": "Interactive T2P (F_Q, the paper's)",
         "it2p-grounded": "Interactive T2P (grounded chooser)",
         "it2p-combined": "Interactive T2P (F_Q x grounded)",
         "it2p-lookahead": "Interactive T2P (look-ahead)",
         "ask-or-act": "Ask or act (conformal, F_Q x grounded)",
         "t2p-read": "Text2Pickup, the command as read"}
SETS = {"unambiguous": "{n} unambiguous", "ambiguous": "{n} ambiguous, no question",
        "one question": "{n} ambiguous, one question",
        "multi-turn": "{n} ambiguous, <=3 questions",
        "all": "all {n}, ask or act",
        "typed: polite": "{n} typed politely", "typed: slip": "{n} with a typing slip",
        "typed: synonym": "{n} other verb/object", "typed: unseen": "{n} words never trained",
        "brightness x0.6": "{n}, images x0.6 as bright", "brightness x1.4": "{n}, images x1.4 as bright"}


@dataclass
class Row:
    system: str
    cases: str
    n: int
    hits: int
    questions: float = 0.0  #: mean number of questions asked per case
    refused: int = 0        #: cases where the simulator refused the question

    @property
    def accuracy(self) -> float:
        return 100.0 * self.hits / self.n

    @property
    def paper(self) -> float | None:
        return PAPER.get((self.system, self.cases))


def case_set(ds: D.Dataset, which: str):
    """[(image id, command, x, y)] of a test set: ``unambiguous`` or ``ambiguous``."""
    if which == "unambiguous":
        return [(c.image, c.text, c.x, c.y) for c in ds.test_commands()]
    if which == "ambiguous":
        return [(c.image, c.text, c.x, c.y) for c in ds.simulator_cases()]
    raise ValueError(f"unknown case set {which!r}")


def _by_image(cases):
    """Runs of consecutive cases on the same image: [(image id, [case index, ...])]."""
    runs = []
    for k, case in enumerate(cases):
        if runs and runs[-1][0] == case[0]:
            runs[-1][1].append(k)
        else:
            runs.append((case[0], [k]))
    return runs


@torch.no_grad()
def t2p_predictions(model, ds, cases, samples: int = T_SAMPLES, seed: int = 0):
    """Argmax pixel (250 px) of M_p per case: MC dropout with ``samples`` passes, or with
    ``samples=0`` one pass with dropout off (all of an image's commands in one batch)."""
    model.eval()
    dev = next(model.parameters()).device
    bank, out = CommandBank(), [None] * len(cases)
    for image, ks in _by_image(cases):
        im = images_to_tensor([ds.image(image)], model.config.input_size).to(dev)
        if samples:
            for k in ks:
                w, n = bank.batch([cases[k][1]])
                m_p, _ = mc_dropout_heatmaps(model, im, w.to(dev), n, samples, seed=seed)
                out[k] = heatmaps.heatmap_argmax(m_p.float().cpu().numpy())
        else:
            w, n = bank.batch([cases[k][1] for k in ks])
            heat = model.decode(model.encode_image(im), model.encoder(w.to(dev), n))
            for k, hm in zip(ks, heat.float().cpu()):
                out[k] = heatmaps.heatmap_argmax(hm.numpy())
    return out


@torch.no_grad()
def baseline_predictions(model, ds, cases):
    """The baseline's regressed pixel (250 px) per case."""
    model.eval()
    dev = next(model.parameters()).device
    bank, out = CommandBank(), [None] * len(cases)
    for image, ks in _by_image(cases):
        im = images_to_tensor([ds.image(image)], model.input_size).to(dev)
        w, n = bank.batch([cases[k][1] for k in ks])
        p = model(im.expand(len(ks), -1, -1, -1), summed_word_vectors(w.to(dev), n))
        for k, (a, b) in zip(ks, p.float().tolist()):
            out[k] = (a * D.IMAGE_SIZE, b * D.IMAGE_SIZE)
    return out


def unambiguous_accuracy(model, kind: str, ds) -> float:
    """Share (0-1) of the 994 test commands a ``t2p`` or ``baseline`` model gets right
    (one deterministic pass): the number training prints after each epoch."""
    cases = case_set(ds, "unambiguous")
    preds = t2p_predictions(model, ds, cases, 0) if kind == "t2p" else baseline_predictions(model, ds, cases)
    return score(kind, "unambiguous", preds, cases).hits / len(cases)


def score(system, which, preds, cases) -> Row:
    hits = sum(heatmaps.is_success(px, py, x, y) for (px, py), (_i, _t, x, y) in zip(preds, cases))
    return Row(system, which, len(cases), int(hits))


def paper_table(ds, t2p, baseline, samples: int = T_SAMPLES) -> list[Row]:
    """The four rows of Fig. 7b for the networks ``t2p`` and ``baseline``."""
    rows = []
    for which in ("unambiguous", "ambiguous"):
        cases = case_set(ds, which)
        rows.append(score("baseline", which, baseline_predictions(baseline, ds, cases), cases))
        rows.append(score("t2p", which, t2p_predictions(t2p, ds, cases, samples), cases))
    order = {"baseline": 0, "t2p": 1}
    return sorted(rows, key=lambda r: (order[r.system], r.cases != "unambiguous"))


def format_table(rows: list[Row]) -> str:
    asks = any(r.questions for r in rows)
    head = f"{'system':40s} {'cases':28s} {'ours':>8s} {'paper':>8s}"
    lines = [head + ("  questions  refused" if asks else "")]
    for r in rows:
        paper = f"{r.paper:7.2f}%" if r.paper is not None else "      -"
        line = (f"{NAMES.get(r.system, r.system):40s} {SETS.get(r.cases, r.cases).format(n=r.n):28s} "
                f"{r.accuracy:7.2f}% {paper}")
        if asks:
            line += f"  {r.questions:9.2f}  {r.refused:7d}"
        lines.append(line)
    return "\n".join(lines)


def plot_fig7b(rows: list[Row], path: str | Path, title="Text2Pickup vs. the baseline (cf. Fig. 7b)"):
    """Bar chart of Fig. 7b (or 8): ours beside the paper's, per system and case set,
    written to ``path`` (a figure of its own: pyplot's state is left as it was)."""
    from matplotlib.figure import Figure
    fig = Figure(figsize=(7, 3.6))
    ax = fig.subplots()
    labels = [f"{r.system}\n{r.cases}" for r in rows]
    xs = np.arange(len(rows))
    ax.bar(xs - 0.2, [r.accuracy for r in rows], 0.4, label="it2p-lite")
    ax.bar(xs + 0.2, [r.paper or 0 for r in rows], 0.4, label="paper", color="lightgray")
    for x, r in zip(xs, rows):
        ax.text(x - 0.2, r.accuracy + 1, f"{r.accuracy:.1f}", ha="center", fontsize=8)
    ax.set_xticks(xs, labels, fontsize=8)
    ax.set_ylabel("success (%)")
    ax.set_ylim(0, 110)
    ax.legend(loc="upper left", fontsize=8)
    ax.set_title(title)
    fig.tight_layout()
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    return Path(path)


#: How people type the dataset's commands, for ``typed_variants``: polite frames, and other
#: words for the verb and the object, some that ``reading`` knows and some it does not
#: (those reach F_T only through their word vectors).
POLITE_FRAMES = ("Please {}.", "Could you {}?", "{}, please!", "Can you {} for me?",
                 "Robot, {}.", "Would you please {}?", "{}. Thanks!", "I want you to {}.")
KNOWN_SYNONYMS = (("grab", "cube"), ("take", "box"), ("get", "brick"), ("lift", "piece"),
                  ("fetch", "object"), ("select", "cube"), ("hand me", "box"))
UNSEEN_SYNONYMS = (("seize", "block"), ("retrieve", "block"), ("snatch", "block"),
                   ("pick up", "square"), ("pick up", "tile"), ("pick up", "item"))
TYPED_KINDS = ("polite", "slip", "synonym", "unseen")


def _slip(word: str, rng) -> str:
    """One typing slip in ``word``: two neighbours swapped, a letter dropped, doubled or
    replaced (never the same word: swapping "ll" in "yellow" is tried again)."""
    while (typed := _one_slip(word, rng)) == word:
        pass
    return typed


def _one_slip(word: str, rng) -> str:
    k = int(rng.integers(len(word) - 1))
    how = rng.integers(4)
    if how == 0:
        return word[:k] + word[k + 1] + word[k] + word[k + 2:]
    if how == 1:
        return word[:k] + word[k + 1:]
    if how == 2:
        return word[:k] + word[k] + word[k:]
    near = "qwertyuiopasdfghjklzxcvbnm"
    return word[:k] + near[(near.index(word[k]) + 1) % 26] + word[k + 1:]


def typed_variants(commands: list[str], kind: str, seed: int = 0) -> list[str | None]:
    """One typed version of each command (None where ``kind`` does not apply): ``polite``
    (capitals, punctuation, a polite frame), ``slip`` (one typing slip in a colour or
    position word), ``synonym`` (another verb and object word that ``reading`` knows) or
    ``unseen`` (one it does not)."""
    if kind not in TYPED_KINDS:
        raise ValueError(f"unknown kind {kind!r} (choose {', '.join(TYPED_KINDS)})")
    rng = np.random.default_rng(seed)
    attributes = {*D.COLOURS, "left", "right", "upper", "lower", "top", "bottom", "middle",
                  "center", "leftmost", "rightmost"}
    out = []
    for c in commands:
        if kind == "polite":
            frame = POLITE_FRAMES[rng.integers(len(POLITE_FRAMES))]
            text = c[0].upper() + c[1:] if rng.random() < 0.5 else c
            out.append(frame.format(text) if frame[0] == "{" else frame.format(c))
        elif kind == "slip":
            words = c.split()
            at = [k for k, w in enumerate(words) if w in attributes]
            if not at:
                out.append(None)
                continue
            k = at[rng.integers(len(at))]
            words[k] = _slip(words[k], rng)
            out.append(" ".join(words))
        else:
            pairs = KNOWN_SYNONYMS if kind == "synonym" else UNSEEN_SYNONYMS
            verb, noun = pairs[rng.integers(len(pairs))]
            if not c.startswith("pick up ") or " block" not in c:
                out.append(None)
                continue
            text = verb + c[len("pick up"):]
            out.append(text.replace(" blocks", " " + noun + "s").replace(" block", " " + noun))
    return out


@torch.no_grad()
def typed_rows(ds: D.Dataset, model, commands=None, read: bool = False, seed: int = 0) -> list[Row]:
    """Text2Pickup (one pass, dropout off) on typed versions of unambiguous commands (default
    the 994 test commands), as typed or, with ``read``, as ``reading.read_command`` reads them:
    one Row per kind of ``TYPED_KINDS``, on the commands the kind applies to."""
    commands = ds.test_commands() if commands is None else commands
    rows = []
    for kind in TYPED_KINDS:
        typed = typed_variants([c.text for c in commands], kind, seed)
        cases = [(c.image, read_command(t).text if read else t, c.x, c.y)
                 for c, t in zip(commands, typed) if t is not None]
        preds = t2p_predictions(model, ds, cases, samples=0)
        rows.append(score("t2p-read" if read else "t2p", f"typed: {kind}", preds, cases))
    return rows


class _Relit:
    """The dataset's images with their brightness scaled by ``factor`` (clipped to 0-255)."""

    def __init__(self, ds: D.Dataset, factor: float):
        self.ds, self.factor = ds, float(factor)

    def image(self, i: int):
        im = self.ds.image(i).astype(np.float32) * self.factor
        return np.clip(np.rint(im), 0, 255).astype(np.uint8)


LIGHTING = (0.6, 1.4)  #: the darker and brighter rooms of ``lighting_rows``


@torch.no_grad()
def lighting_rows(ds: D.Dataset, model, factors=LIGHTING, commands=None) -> list[Row]:
    """Text2Pickup (one pass, dropout off) on the 994 test commands (or ``commands``) with
    every image's brightness scaled by each of ``factors`` (past the paper): one Row each."""
    commands = ds.test_commands() if commands is None else commands
    cases = [(c.image, c.text, c.x, c.y) for c in commands]
    return [score("t2p", f"brightness x{f:g}", t2p_predictions(model, _Relit(ds, f), cases, samples=0),
                  cases) for f in factors]
