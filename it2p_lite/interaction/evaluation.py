"""The interactive rows of the table (Fig. 8 and past it): policies played on the test cases
with the answering simulator, and calibrated ask-or-act on all 1,259 test cases; past the
paper, the refusal of impossible commands (``impossible``) and the policies played with the
truthful answerer (``simulator``'s "truthful" mode) on all 1,259.

Introduced in lesson 06 (``notebooks/06_interactive_loop.ipynb``).
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .. import data as D
from ..table import Row
from .ask_or_act import AMBIGUOUS_SHARE, LEVEL, act_score
from .choosers import CombinedChooser, FQChooser, GroundedChooser, LookaheadChooser
from .impossible import image_impossible_commands
from .dialogue import play
from .policy import ConfidentStop, Policy, ask_or_act, multi_turn, one_question, with_refusal
from .simulator import unambiguous_case


def ask_or_act_cases(ds: D.Dataset) -> list[tuple[D.SimulatorCase, list[str], bool]]:
    """All 1,259 test cases as (case, questions the simulator accepts, ambiguous): the 994
    unambiguous commands accept only "This one?" (``question_certain``'s rule), the 265
    ambiguous cases their ``question_ambiguous`` list."""
    out = [(D.SimulatorCase(c.image, c.text, c.x, c.y, "", ""), ["this"], False)
           for c in ds.test_commands()]
    questions = {i: ds.questions("ambiguous", i) for i in ds.simulator}  # one file an image
    for case in ds.simulator_cases():
        out.append((case, questions[case.image].get(case.text, []), True))
    return out


def table_policies(fq: FQChooser, grounded: GroundedChooser, tau: float | None = None
                   ) -> list[tuple[str, str, Policy]]:
    """(system, case set, policy) of each interactive row: one question with each chooser,
    then dialogues of at most 3 questions with F_Q x grounded and the look-ahead. The
    learned dialogue stops when ask-or-act would act (threshold ``tau``), or, with no
    ``tau``, when ``policy.confident`` holds, as the look-ahead's always does."""
    combined = CombinedChooser(fq, grounded)
    stop = ask_or_act(combined, grounded, tau).stop if tau is not None else ConfidentStop()
    return [("it2p", "one question", one_question(fq)),
            ("it2p-grounded", "one question", one_question(grounded)),
            ("it2p-combined", "one question", one_question(combined)),
            ("it2p-lookahead", "one question", one_question(LookaheadChooser())),
            ("it2p-combined", "multi-turn", multi_turn(combined, stop)),
            ("it2p-lookahead", "multi-turn", multi_turn(LookaheadChooser(), ConfidentStop()))]


def interactive_rows(ds: D.Dataset, robot, policies, cases=None) -> list[Row]:
    """One row per (system, case set, policy) of ``policies`` (``table_policies``), played
    on the 265 ambiguous cases (or ``cases``)."""
    cases = ds.simulator_cases() if cases is None else cases
    rows = []
    for name, which, policy in policies:
        episodes = [play(robot, ds, c, policy) for c in cases]
        rows.append(Row(name, which, len(episodes), sum(e.success for e in episodes),
                        questions=float(np.mean([len(e.questions) for e in episodes])),
                        refused=sum(e.refused for e in episodes)))
    return rows


@dataclass
class AskOrActResult:
    level: float
    tau: float
    success: int          #: of all cases
    n: int
    asked_unambiguous: int  #: needless questions
    n_unambiguous: int
    asked_ambiguous: int
    n_ambiguous: int
    refused: int
    n_calibration: int = 0
    acted_wrong: int = 0    #: picks made without asking that missed

    @property
    def needless_rate(self) -> float:
        """Questions asked of unambiguous commands, % (every ``*_rate`` is a percent)."""
        return 100.0 * self.asked_unambiguous / max(1, self.n_unambiguous)


def evaluate_ask_or_act(robot, ds: D.Dataset, policy: Policy, cases=None, level: float = LEVEL,
                        n_calibration: int = 0) -> AskOrActResult:
    """Play ``policy`` (``policy.ask_or_act``) on the test cases (default all 1,259)."""
    cases = ask_or_act_cases(ds) if cases is None else cases
    eps = [(play(robot, ds, c, policy, valid=v), amb) for c, v, amb in cases]
    return AskOrActResult(
        level=level, tau=getattr(policy.stop, "tau", float("nan")),
        success=sum(e.success for e, _ in eps), n=len(eps),
        asked_unambiguous=sum(bool(e.questions) for e, a in eps if not a),
        n_unambiguous=sum(not a for _, a in eps),
        asked_ambiguous=sum(bool(e.questions) for e, a in eps if a),
        n_ambiguous=sum(a for _, a in eps), refused=sum(e.refused for e, _ in eps),
        n_calibration=n_calibration,
        acted_wrong=sum(not e.questions and not e.success for e, _ in eps))


def ask_or_act_row(ds: D.Dataset, robot, policy: Policy, cases=None, level: float = LEVEL,
                   n_calibration: int = 0) -> tuple[Row, AskOrActResult]:
    """(Row, AskOrActResult) of calibrated ask-or-act on all 1,259 test cases (or ``cases``)."""
    res = evaluate_ask_or_act(robot, ds, policy, cases, level, n_calibration)
    row = Row("ask-or-act", "all", res.n, res.success,
              questions=(res.asked_unambiguous + res.asked_ambiguous) / res.n, refused=res.refused)
    return row, res


def level_text(level: float) -> str:
    """A level as the curve prints it: two decimals, three when it has three (0.985)."""
    return f"{level:.2f}" if round(level, 2) == level else f"{level:.3f}"


#: The levels of the ask-or-act curve (KnowNo's and IntroPlan's way of reporting).
CURVE_LEVELS = (0.80, 0.85, 0.90, 0.93, 0.95, 0.97, 0.98, 0.985, 0.99)


@dataclass
class CurvePoint:
    """Calibrated ask-or-act at one level on the test cases."""
    level: float
    tau: float
    success: int        #: of all n cases
    n: int
    asked: int          #: cases where the robot asked (its help rate, times n)
    needless: int       #: of those, unambiguous commands (over-asking)
    n_unambiguous: int
    overstep: int       #: picked without asking and missed (over-stepping)

    @property
    def success_rate(self) -> float:
        return 100 * self.success / self.n

    @property
    def help_rate(self) -> float:
        return 100 * self.asked / self.n

    @property
    def needless_rate(self) -> float:
        return 100 * self.needless / max(1, self.n_unambiguous)

    @property
    def overstep_rate(self) -> float:
        return 100 * self.overstep / self.n


def ask_or_act_curve(robot, ds: D.Dataset, chooser, grounded: GroundedChooser, calibration,
                     levels=CURVE_LEVELS, cases=None) -> list[CurvePoint]:
    """Success against help rate of calibrated ask-or-act (``policy.ask_or_act``) at each
    of ``levels``, tau from ``calibration`` (``ask_or_act.Calibration``). Each case (default
    all 1,259) is played twice, picking at once and asking one question with ``chooser``;
    a level's tau then says which of the two the robot does, since ``CalibratedStop`` decides
    on the first maps alone."""
    cases = ask_or_act_cases(ds) if cases is None else cases
    act_now, ask_one = Policy(chooser, max_questions=0), one_question(chooser)
    played = []
    for case, valid, ambiguous in cases:
        acted = play(robot, ds, case, act_now, valid=valid)  # looks at the image, keeps the maps
        m_p, m_u = robot.heatmaps(case.text)
        score = act_score(grounded.scores(robot, case.text, m_p, m_u), case.text, robot.vocabulary)
        asked = play(robot, ds, case, ask_one, valid=valid)
        played.append((score, acted.success, asked.success, ambiguous))
    points = []
    for level in levels:
        tau = calibration.threshold(level)
        act = [s <= tau for s, *_ in played]
        points.append(CurvePoint(
            level, tau, n=len(played),
            success=sum(a_ok if a else q_ok for a, (_, a_ok, q_ok, _) in zip(act, played)),
            asked=sum(not a for a in act),
            needless=sum(not a and not amb for a, (*_, amb) in zip(act, played)),
            n_unambiguous=sum(not amb for *_, amb in played),
            overstep=sum(a and not a_ok for a, (_, a_ok, _, _) in zip(act, played))))
    return points


def curve_table(points: list[CurvePoint]) -> str:
    """The curve as a Markdown table."""
    lines = ["| level | tau | success | asked (help rate) | needless questions | picked wrong without asking |",
             "|---|---|---|---|---|---|"]
    for p in points:
        lines.append(f"| {level_text(p.level)} | {p.tau:.3f} | {p.success_rate:.2f}% | {p.help_rate:.1f}% | "
                     f"{p.needless_rate:.1f}% ({p.needless} of {p.n_unambiguous}) | "
                     f"{p.overstep_rate:.2f}% |")
    return "\n".join(lines)


def plot_curve(points: list[CurvePoint], path):
    """Success against help rate, one point a level, written to ``path`` (its own figure:
    pyplot's state is left as it was)."""
    from matplotlib.figure import Figure
    fig = Figure(figsize=(6.4, 3.8))
    ax = fig.subplots()
    ax.plot([p.help_rate for p in points], [p.success_rate for p in points], "o-")
    for p in points:
        ax.annotate(level_text(p.level), (p.help_rate, p.success_rate), xytext=(4, -10),
                    textcoords="offset points", fontsize=7)
    ax.axvline(100 * AMBIGUOUS_SHARE, color="k", ls=":", lw=1)
    ax.text(100 * AMBIGUOUS_SHARE, ax.get_ylim()[0], " share of ambiguous cases", fontsize=7,
            va="bottom")
    ax.set_xlabel("help rate: cases where the robot asked (%)")
    ax.set_ylabel("success on all test cases (%)")
    ax.set_title("Calibrated ask-or-act, level 0.80-0.99", fontsize=9)
    fig.tight_layout()
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    return Path(path)


# ------------------------------------------------------------------ impossible commands
@dataclass
class RefusalResult:
    """Refusals on the test images: impossible commands refused, and false refusals of the
    possible ones (unambiguous and ambiguous)."""
    tau: float
    impossible_refused: int
    n_impossible: int
    unambiguous_refused: int
    n_unambiguous: int
    ambiguous_refused: int
    n_ambiguous: int


def evaluate_refusal(ds: D.Dataset, robot, refuse, images=None) -> RefusalResult:
    """``refuse`` (``impossible.RefuseAbsentColour``) on the test images (or ``images``):
    the impossible commands made from each image's commands (``image_impossible_commands``:
    a colour word swapped for each colour the image lacks), its unambiguous commands and
    its ambiguous simulator cases. The rule reads F_T's maps only, no MC sampling."""
    ids = list(ds.test_ids) if images is None else list(images)
    counts = dict(imp=0, n_imp=0, un=0, n_un=0, amb=0, n_amb=0)
    for i in ids:
        robot.look(ds.image(i))
        for text, _ in image_impossible_commands(ds, i, robot.vocabulary):
            counts["n_imp"] += 1
            counts["imp"] += refuse.absent(robot, text) is not None
        for c in ds.commands.get(i, []):
            counts["n_un"] += 1
            counts["un"] += refuse.absent(robot, c.text) is not None
        for c in ds.simulator.get(i, []):
            counts["n_amb"] += 1
            counts["amb"] += refuse.absent(robot, c.text) is not None
    return RefusalResult(refuse.tau, counts["imp"], counts["n_imp"], counts["un"], counts["n_un"],
                         counts["amb"], counts["n_amb"])


def format_refusal(res: RefusalResult) -> str:
    """The refusal's three rows, as the README's table prints them."""
    pct = lambda k, n: f"{100 * k / max(n, 1):6.2f}%"
    return "\n".join([
        f"{'refusal (colour score < ' + format(res.tau, '.3f') + ')':40s} {'cases':28s} {'refused':>8s}",
        f"{'':40s} {f'{res.n_impossible} impossible commands':28s} {pct(res.impossible_refused, res.n_impossible)}",
        f"{'':40s} {f'{res.n_unambiguous} unambiguous (false)':28s} {pct(res.unambiguous_refused, res.n_unambiguous)}",
        f"{'':40s} {f'{res.n_ambiguous} ambiguous (false)':28s} {pct(res.ambiguous_refused, res.n_ambiguous)}"])


# ------------------------------------------------------------------ the truthful answerer
def truthful_cases(ds: D.Dataset) -> list[tuple[D.SimulatorCase, bool]]:
    """All 1,259 test cases as (case, ambiguous) for the truthful answerer: the 994
    unambiguous commands with their block's colour and position (``unambiguous_case``),
    then the 265 ambiguous simulator cases."""
    return ([(unambiguous_case(ds, c), False) for c in ds.test_commands()]
            + [(c, True) for c in ds.simulator_cases()])


@dataclass
class TruthfulRow:
    """A policy played with the truthful answerer on unambiguous and ambiguous cases."""
    system: str
    cases: str
    n: int
    success: int
    n_ambiguous: int
    questions_ambiguous: float  #: mean questions asked on the ambiguous cases
    asked_unambiguous: int      #: unambiguous cases where the robot asked (needless)
    n_unambiguous: int
    refused_commands: int = 0   #: cases whose command the robot refused

    @property
    def accuracy(self) -> float:
        return 100.0 * self.success / max(1, self.n)

    @property
    def needless_rate(self) -> float:
        """Questions asked of unambiguous commands, % (every ``*_rate`` is a percent)."""
        return 100.0 * self.asked_unambiguous / max(1, self.n_unambiguous)


def truthful_policies(fq: FQChooser, grounded: GroundedChooser, tau: float,
                      refusal_tau: float | None = None) -> list[tuple[str, str, Policy]]:
    """(system, dialogue, policy) of the truthful rows, all with F_T x grounded: one question
    (the paper's protocol); ask-or-act at ``tau``, at most one question; and the shipped
    policy, ask-or-act at ``tau`` judging again after each answer (at most 3 questions). The
    last two refuse impossible commands (``refusal_tau``, default the shipped threshold)."""
    combined = CombinedChooser(fq, grounded)
    aoa = ask_or_act(combined, grounded, tau)
    return [("it2p-combined", "one question", one_question(combined)),
            ("ask-or-act", "one question at most", with_refusal(aoa, refusal_tau)),
            ("shipped", "ask-or-act", with_refusal(multi_turn(combined, aoa.stop), refusal_tau))]


def truthful_rows(ds: D.Dataset, robot, policies, cases=None) -> list[TruthfulRow]:
    """Each of ``policies`` (``truthful_policies``) played with the truthful answerer on
    ``cases`` (default ``truthful_cases``: all 1,259)."""
    cases = truthful_cases(ds) if cases is None else cases
    rows = []
    for name, which, policy in policies:
        eps = [(play(robot, ds, c, policy, mode="truthful"), amb) for c, amb in cases]
        amb_q = [len(e.questions) for e, a in eps if a]
        rows.append(TruthfulRow(
            name, which, len(eps), sum(e.success for e, _ in eps), len(amb_q),
            float(np.mean(amb_q)) if amb_q else 0.0,
            sum(bool(e.questions) for e, a in eps if not a), sum(not a for _, a in eps),
            sum(e.refused_command for e, _ in eps)))
    return rows


TRUTHFUL_NAMES = {("it2p-combined", "one question"): "Truthful: F_Q x grounded, one question",
                  ("ask-or-act", "one question at most"): "Truthful: ask or act, <=1 question",
                  ("shipped", "ask-or-act"): "Truthful: ask or act, <=3 (shipped)"}


def format_truthful(rows: list[TruthfulRow]) -> str:
    """The truthful rows: success on all cases, mean questions per ambiguous case, needless
    questions (share of the unambiguous cases asked), commands refused."""
    lines = [f"{'system (truthful answerer)':40s} {'cases':28s} {'ours':>8s}  {'q/amb':>6s}  "
             f"{'needless':>8s}  {'refused':>7s}"]
    for r in rows:
        lines.append(f"{TRUTHFUL_NAMES.get((r.system, r.cases), r.system + ', ' + r.cases):40s} "
                     f"{f'all {r.n} ({r.n_ambiguous} ambiguous)':28s} {r.accuracy:7.2f}%  "
                     f"{r.questions_ambiguous:6.2f}  {r.needless_rate:7.2f}%  "
                     f"{r.refused_commands:7d}")
    return "\n".join(lines)
