"""Beyond the paper: a look-ahead question chooser (no training) and a multi-turn dialogue.

The look-ahead asks F_T itself which question would help: for every answer the simulator
could give, the answer's words are appended to the command, and all augmented commands go
through F_T in one deterministic batch. A question scores the expected uncertainty of the
maps its answers would give; "This one?" scores the uncertainty of acting now.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from . import data as D
from .language import tokenize
from .simulator import QUESTION_WORDS, answer, extend_command, repeats  # noqa: F401 (repeats: API)
from .uncertainty import ucb_map

# Thresholds, all read from ``calibrate()`` on 46 training images (138 unambiguous, 263
# ambiguous, 261 ambiguous + one valid answer), never from the 265 test cases.
#: Asking must lower the expected uncertainty by this much to beat "This one?": the 95th
#: percentile (0.215) of that gain on unambiguous commands ("this" on 95% of them; on 14%
#: of the ambiguous ones).
QUESTION_MARGIN = 0.22
#: Penalty on a question of the kind the command already uses (colour / position): people
#: resolve "the left block" by colour and "the green block" by position. The look-ahead's
#: best question is valid for 76% of ambiguous commands with 0, 90% with 0.4 (no gain above).
SAME_KIND = 0.40
#: A question ranks after "This one?" if its ``plausible`` value is below this.
MIN_PLAUSIBLE = 0.02
#: The stopping rule (``confident``): M_p's peak holds >= CONFIDENT_SHARE of what an ideal
#: one-block map holds, and max M_u <= MAX_UNCERTAINTY. It passes 96% of unambiguous
#: commands, 84% of answered ones and 4.6% of ambiguous ones.
CONFIDENT_SHARE = 0.80
MAX_UNCERTAINTY = 0.12
MAX_QUESTIONS = 3
POSITION_WORDS = {"upper", "lower", "left", "right", "middle", "top", "bottom", "leftmost",
                  "rightmost", "center", "centre"}
#: Position questions along each direction between two blocks (degrees; image rows grow
#: downwards, so 45 runs from upper left to lower right).
AXES = {0: ("left", "right"), 45: ("upperleft", "lowerright"), 90: ("upper", "lower"),
        135: ("upperright", "lowerleft")}
MIN_SEPARATION = 35.0  #: px between two candidate blocks' centres (a block is ~30 px wide)

_C = D.cell_centres()
_CELLS = torch.tensor(np.stack(np.meshgrid(_C, _C, indexing="ij"), -1).reshape(-1, 2))  # (row, col) px


def near_peak(heat: torch.Tensor) -> torch.Tensor:
    """(N, 64, 64) maps -> (N, 4096) bool: cells within the success radius (20 px at 256 px)
    of each map's argmax."""
    peak = _CELLS[heat.flatten(1).argmax(1)]                      # (N, 2)
    dist = torch.cdist(peak[:, None].double(), _CELLS[None].double())[:, 0]
    return dist * 256 / D.IMAGE_SIZE < D.SUCCESS_PX_256


def as_mass(heat: torch.Tensor) -> torch.Tensor:
    """Heatmaps clamped at 0 and normalised to sum 1 (a flat map becomes uniform)."""
    m = heat.flatten(1).clamp_min(0).double()
    s = m.sum(1, keepdim=True)
    return torch.where(s > 0, m / s.clamp_min(1e-12), torch.full_like(m, 1 / m.shape[1]))


def _share(heat: torch.Tensor) -> torch.Tensor:
    heat = heat.reshape(-1, *heat.shape[-2:])
    return (as_mass(heat) * near_peak(heat)).sum(1).float()


_IDEAL = float(_share(torch.from_numpy(D.gaussian_heatmap(125.0, 125.0)))[0])


def peak_share(heat: torch.Tensor) -> torch.Tensor:
    """Share of each map's positive mass within 20 px of its argmax, over the share an
    ideal one-block map (the training target, eq. 2) holds: about 1 for one block, 0.5 for
    two equal blocks. Our uncertainty of a map is U = 1 - peak_share."""
    return _share(heat) / _IDEAL


def command_kinds(command: str) -> dict[str, bool]:
    """Does ``command`` name a colour / a position? ``{"colour": ..., "position": ...}``."""
    words = set(tokenize(command))
    return {"colour": bool(words & set(D.COLOURS)), "position": bool(words & POSITION_WORDS)}


def answer_options(label: str) -> list[str]:
    """The labels whose words the simulator could append when asked ``label``: any colour
    for a colour question; this or any other position label for a position question."""
    if label == "this":
        return []
    return list(D.COLOURS) if label in D.COLOURS else list(D.POSITIONS)


@dataclass
class Lookahead:
    """The look-ahead's view of one command.

    - ``expected[q]`` = sum_a p(a) U(F_T(C + a)) over ``answer_options(q)``, with p(a) the
      share of the current M_p's mass within 20 px of the peak of F_T(C + a), normalised
      over the options (answers pointing at a suspected block are likely);
      ``expected["this"]`` = U(now) - QUESTION_MARGIN: acting now.
    - ``plausible[q]``: would a person see q as a question about the candidates?
      p("yes") times the peak share of F_T(C + q) (a colour no candidate has gives a vague
      map); a position question must also lie along the direction between M_p's two
      strongest candidates (``candidate_axis``: "upper or lower?" for blocks one above
      the other), else 0.

    In the simulator all colour questions have the same answers (the intended colour), as
    do all position questions: ``expected`` (plus SAME_KIND for a question of the kind the
    command already uses) picks the kind, ``plausible`` the question in it."""
    command: str
    expected: dict
    plausible: dict
    same_kind: dict

    def ranked(self) -> list[str]:
        """Allowed labels (none repeats a command word), best first: "This one?" first when
        no plausible question's ``expected`` beats acting now, else after those that do."""
        qs = [q for q in LABELS if not repeats(q, self.command)]
        qs.sort(key=lambda q: (self.plausible[q] < MIN_PLAUSIBLE,
                               self.expected[q] + SAME_KIND * self.same_kind[q],
                               -self.plausible[q], D.QUESTIONS.index(q)))
        now, useful = self.expected["this"], [q for q in qs if self.plausible[q] >= MIN_PLAUSIBLE]
        if not useful or now <= min(self.expected[q] for q in useful):
            return ["this"] + qs
        k = next((j for j, q in enumerate(qs) if q not in useful or self.expected[q] >= now), len(qs))
        return qs[:max(k, 1)] + ["this"] + qs[max(k, 1):]


LABELS = [q for q in D.QUESTIONS if q != "this"]


def augmented_commands(command: str) -> list[str]:
    """The command, then the command with each label's words appended (``LABELS`` order)."""
    return [command] + [" ".join([command.strip(), *QUESTION_WORDS[q]]) for q in LABELS]


@torch.no_grad()
def augmented_heatmaps(t2p, feats, bank, commands: list[str]) -> torch.Tensor:
    """F_T's heatmaps (N, 64, 64) for all ``commands`` on one encoded image: one batched
    pass, dropout off (the M_p of eqs. 3-5 with no sampling)."""
    t2p.eval()
    w, n = bank.batch(commands)
    return t2p.decode(feats, t2p.encoder(w, n))


def candidate_axis(m_p) -> tuple[str, str]:
    """The pair of position labels along the direction between M_p's two strongest
    candidates: its argmax and its highest cell MIN_SEPARATION px or more away."""
    m = torch.as_tensor(m_p).float().flatten().clamp_min(0)
    a = _CELLS[m.argmax()]
    far = torch.cdist(a[None, None].double(), _CELLS[None].double())[0, 0] >= MIN_SEPARATION
    b = _CELLS[torch.where(far, m, torch.full_like(m, -1)).argmax()]
    (dy, dx) = (b - a).tolist()
    angle = np.degrees(np.arctan2(dy, dx)) % 180
    return AXES[min(AXES, key=lambda d: min(abs(angle - d), 180 - abs(angle - d)))]


def score_maps(command: str, heat: torch.Tensor, m_p, m_u) -> Lookahead:
    """The look-ahead from F_T's maps ``heat`` of ``augmented_commands(command)`` and the
    current MC-dropout M_p, M_u (eqs. 3-5): acting now is judged on the UCB map M_c of
    eq. (6), which spreads where dropout samples disagree."""
    m_p, m_u = torch.as_tensor(m_p).float(), torch.as_tensor(m_u).float()
    u = (1 - peak_share(heat)).tolist()
    u[0] = float(1 - peak_share(ucb_map(m_p, m_u))[0])
    now = as_mass(m_p[None])[0]
    near = near_peak(heat[1:])
    yes = (near * now).sum(1).tolist()                        # p(answer) before normalising
    k = {q: j for j, q in enumerate(LABELS)}
    axis = candidate_axis(m_p)
    kinds = command_kinds(command)
    expected, plausible, same = {"this": u[0] - QUESTION_MARGIN}, {}, {}
    for q in LABELS:
        opts = answer_options(q)
        w = np.array([yes[k[a]] for a in opts])
        w = w / w.sum() if w.sum() > 0 else np.full(len(opts), 1 / len(opts))
        kind = "colour" if q in D.COLOURS else "position"
        expected[q] = float(w @ np.array([u[1 + k[a]] for a in opts]))
        same[q] = kinds[kind]
        plausible[q] = yes[k[q]] * (1 - u[1 + k[q]])
        if kind == "position" and q not in axis:
            plausible[q] = 0.0
    return Lookahead(command, expected, plausible, same)


@torch.no_grad()
def lookahead(robot, command: str, m_p=None, m_u=None) -> Lookahead:
    """Look-ahead for ``command`` on the robot's current image: the 15 augmented commands
    in one batch; ``m_p``, ``m_u``: the command's MC-dropout maps (computed if not given)."""
    if m_p is None or m_u is None:
        m_p, m_u = robot.heatmaps(command)
    heat = augmented_heatmaps(robot.t2p, robot.features(), robot.bank, augmented_commands(command))
    return score_maps(command, heat, m_p, m_u)


# ---------------------------------------------------------------- the dialogue
def known_kinds(command: str, answered: list[str] = ()) -> set[str]:
    """Kinds of attribute whose answer the robot already knows: the colour once the command
    names one (the block has one colour), the position once a position question was
    answered (the simulator gives the same word again). Asking those is pointless."""
    known = {"colour"} if command_kinds(command)["colour"] else set()
    return known | {"position" for q in answered if q in D.POSITIONS}


#: Learned choosers -> the Robot method that scores the 15 questions.
CHOOSERS = {"learned": "question_scores", "grounded": "grounded_scores",
            "combined": "combined_scores"}


def choose(robot, chooser: str, command: str, m_p, m_u, this: bool = True,
           skip: set[str] = frozenset(), exclude=()) -> str | None:
    """The robot's next question: ``"learned"`` (F_Q's best label, V_Q from the UCB map of
    eq. 6), ``"grounded"`` (``grounded.GroundedChooser``), ``"combined"`` (the two as a
    product of experts, ``grounded.combined_scores``) or ``"lookahead"``; never one that repeats a command word, is of a kind in
    ``skip`` ("colour", "position") or in ``exclude``, nor "This one?" unless ``this``;
    None if none is left."""
    if chooser == "lookahead":
        ranked = lookahead(robot, command, m_p, m_u).ranked()
    elif chooser in CHOOSERS:
        from .questions import rank_questions
        ranked = rank_questions(getattr(robot, CHOOSERS[chooser])(command, m_p, m_u))
    else:
        raise ValueError(f"unknown chooser {chooser!r} ({', '.join([*CHOOSERS, 'lookahead'])})")
    kind = lambda q: "colour" if q in D.COLOURS else "position"
    return next((q for q in ranked if q not in exclude and ((q == "this" and this) or
                 (q != "this" and not repeats(q, command) and kind(q) not in skip))), None)


def confident(m_p, m_u) -> bool:
    """The stopping rule: M_p's peak holds CONFIDENT_SHARE of an ideal map's share and the
    MC-dropout uncertainty M_u (eq. 5) stays below MAX_UNCERTAINTY everywhere."""
    return (float(peak_share(torch.as_tensor(m_p).float())[0]) >= CONFIDENT_SHARE
            and float(torch.as_tensor(m_u).max()) <= MAX_UNCERTAINTY)


def play_dialogue(robot, ds: D.Dataset, case: D.SimulatorCase, chooser: str = "lookahead",
                  max_questions: int = MAX_QUESTIONS, stop=True, confirm: bool = False,
                  skip_known: bool = True, valid: list[str] | None = None):
    """IT2P on one case, the one loop every row of the table plays: until the robot is
    sure (``stop``), ask ``chooser``'s best question (at most ``max_questions``), append
    the answer, run F_T again; then pick M_p's argmax.

    ``stop``: True = ``confident(M_p, M_u)``, False = never, or a function
    ``stop(robot, command, m_p, m_u) -> bool`` (``ask_or_act.calibrated_stop``).
    "This one?" is asked only with ``confirm`` ("yes" = success, "no" or refused =
    failure). With ``skip_known`` it also ends when no question could tell anything new
    (``known_kinds``). ``valid``: the questions the simulator accepts (default: the case's list in
    ``question_ambiguous``)."""
    from .interact import Episode
    if valid is None:  # the simulator's secret, never shown to the robot
        valid = ds.questions("ambiguous", case.image).get(case.text, [])
    if stop is True:
        stop = lambda _robot, _command, m_p, m_u: confident(m_p, m_u)
    robot.look(ds.image(case.image))
    ep = Episode(case, command=case.text)
    m_p, m_u = robot.heatmaps(ep.command)
    while len(ep.questions) < max_questions and not (stop and stop(robot, ep.command, m_p, m_u)):
        skip = known_kinds(ep.command, ep.questions) if skip_known else set()
        q = choose(robot, chooser, ep.command, m_p, m_u, this=confirm, skip=skip,
                   exclude=ep.questions)
        if q is None:
            break
        ep.questions.append(q)
        pointed = robot.point(m_p)
        ans = answer(case, q, ep.command, valid, pointed=pointed)
        ep.answers.append(ans)
        if not ans.ok or ans.done:
            ep.refused = ans.refused
            ep.point, ep.success = pointed, ans.ok
            return ep
        ep.command = extend_command(ep.command, ans)
        m_p, m_u = robot.heatmaps(ep.command)
    ep.point = robot.point(m_p)
    ep.success = D.is_success(*ep.point, case.x, case.y)
    return ep


def play_lookahead_one_question(robot, ds: D.Dataset, case: D.SimulatorCase):
    """``interact.play_one_question`` with the look-ahead's best question."""
    from .interact import play_one_question
    return play_one_question(robot, ds, case, "lookahead")


# ---------------------------------------------------------------- thresholds
@torch.no_grad()
def calibrate(ds: D.Dataset, robot, images=None, seed: int = 0) -> dict:
    """The statistics the thresholds above were read from, on training images only
    (default: every 10th from the third, 46 images): per image 3 unambiguous commands, all
    ambiguous ones, and each ambiguous one with one of its valid answers appended.
    Returns, per set, rows of (peak share of M_p, max M_u, the look-ahead's gain
    U(now) - min E[U] over plausible questions, whether its best question other than
    "This one?" is a valid one: 1, 0, or NaN for commands with no valid list)."""
    rng = np.random.default_rng(seed)
    images = ds.train_ids[2::10] if images is None else images
    stats = {"unambiguous": [], "ambiguous": [], "answered": []}
    for i in images:
        robot.look(ds.image(i))
        cmds = ds.commands.get(i, [])
        picked = rng.choice(len(cmds), min(3, len(cmds)), replace=False)
        sets = {"unambiguous": [(cmds[k].text, None) for k in picked], "ambiguous": [], "answered": []}
        for c, valid in ds.questions("ambiguous", i).items():
            sets["ambiguous"].append((c, valid))
            qs = [q for q in valid if q != "this" and not repeats(q, c)]
            if qs:
                sets["answered"].append((" ".join([c, *QUESTION_WORDS[qs[rng.integers(len(qs))]]]), None))
        for name, items in sets.items():
            for c, valid in items:
                m_p, m_u = robot.heatmaps(c)
                la = lookahead(robot, c, m_p, m_u)
                asks = [q for q in LABELS if not repeats(q, c) and la.plausible[q] >= MIN_PLAUSIBLE]
                gain = la.expected["this"] + QUESTION_MARGIN - min([la.expected[q] for q in asks] or [np.inf])
                best = next(q for q in la.ranked() if q != "this")
                stats[name].append((float(peak_share(m_p)[0]), float(m_u.max()), gain,
                                    np.nan if valid is None else float(best in valid)))
    return {k: np.array(v) for k, v in stats.items()}
