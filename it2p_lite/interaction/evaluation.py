"""The interactive rows of the table (Fig. 8 and past it): policies played on the test cases
with the answering simulator, and calibrated ask-or-act on all 1,259 test cases.

Introduced in lesson 06 (``notebooks/06_interactive_loop.ipynb``).
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .. import data as D
from ..evaluate import Row
from .ask_or_act import AMBIGUOUS_SHARE, LEVEL, act_score
from .choosers import CombinedChooser, FQChooser, GroundedChooser, LookaheadChooser
from .loop import play
from .policy import ConfidentStop, Policy, ask_or_act, multi_turn, one_question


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
        return self.asked_unambiguous / max(1, self.n_unambiguous)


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


#: The levels of the ask-or-act curve (KnowNo's and IntroPlan's way of reporting).
CURVE_LEVELS = (0.80, 0.85, 0.90, 0.93, 0.95, 0.97, 0.98, 0.99)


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
        lines.append(f"| {p.level:.2f} | {p.tau:.3f} | {p.success_rate:.2f}% | {p.help_rate:.1f}% | "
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
        ax.annotate(f"{p.level:.2f}", (p.help_rate, p.success_rate), xytext=(4, -10),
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
