"""The interactive rows of the table (Fig. 8 and past it): policies played on the test cases
with the answering simulator, and calibrated ask-or-act on all 1,259 test cases.

Introduced in lesson 06 (``notebooks/06_interactive_loop.ipynb``).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .. import data as D
from ..evaluate import Row
from .ask_or_act import LEVEL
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
