"""The robot's policy, one object that every entry point takes (``predict``, the demo, the
panel, the table's rows, ask-or-act, ``bench``): which question to ask (a chooser of
``choosers``), when to stop asking (a stopping rule), at most how many questions, whether
"This one?" may be asked, and whether to skip questions whose answer is already known.
When it may not ask (the limit is reached or no question is left) it picks M_p's argmax.

``shipped_policy()`` is the default: F_Q x grounded (``CombinedChooser``), asking only
while ask-or-act's calibrated rule says the command does not name one block yet
(``ask_or_act.CalibratedStop`` with the threshold shipped beside the chooser): it acts at
once or asks, and after each answer it decides again, up to MAX_QUESTIONS questions; it
refuses a command naming a colour it sees no block of (``impossible``, the threshold of
``weights/refusal.json``), at every turn; it never picks on words it did not follow
(``reading``: it asks first). ``Policy.decide`` says what the robot does next:
pick, ask or refuse, and the sentence it says; ``Policy.respond`` does it on a whole
dialogue as the person said it (``exclusion.Heard``: negations, answers of "no").

Introduced in lesson 06 (``notebooks/06_interactive_loop.ipynb``).
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import torch

from ..vocabulary import PAPER, Vocabulary
from ..weights import act_threshold, refusal_threshold
from .ask_or_act import CalibratedStop
from .choosers import CombinedChooser, FQChooser, GroundedChooser
from .exclusion import (PLACE_LABEL, SEPARATION_PX, Heard, blocks_left, disk, kept_cells,
                        ruled_out_maps, seen_blocks)
from .impossible import RefuseAbsentColour, colour_scores, refusal_text
from .maps import command_kinds, peak_share, question_labels
from .relations import distinct_blocks, resolve
from .simulator import question_text, repeats

# The confident stopping rule, read from ``lookahead.calibrate()`` on 46 training images:
# M_p's peak holds >= CONFIDENT_SHARE of what an ideal one-block map holds, and max M_u <=
# MAX_UNCERTAINTY. It passes 96% of unambiguous commands, 84% of answered ones and 4.6% of
# ambiguous ones.
CONFIDENT_SHARE = 0.80
MAX_UNCERTAINTY = 0.12
MAX_QUESTIONS = 3  #: the multi-turn dialogue's limit
NOTHING_LEFT = 0.05  #: share of M_p left once blocks are ruled out, below which none is left
ALL_RULED_OUT = "Every block I see is one you ruled out."  #: what the robot says then
#: What the robot says when it may ask no more and did not follow the command or the answer.
NOT_FOLLOWED = "I can't follow that. Say it like 'pick up the red block'."
UNCLEAR = "I can't tell which block you mean. Say its colour."  #: a relation naming no one block
# A "no" says less than a colour, so each earns one more question, up to MAX_AFTER_NO. Read on
# the yes/no person on 311 training cases (``negation_cases.training_cases`` of the training
# images, every 6th) before ONE_LEFT: up to 3 questions 93.89% (1.56 a case), 4: 95.50%
# (1.61), 5: 96.78% (1.64).
MAX_AFTER_NO = 4
# Once a question was answered "no" (``Policy.respond``), the robot reasons over the blocks
# it sees (``exclusion.blocks_left``): it picks the block left without asking again once
# its share of M_p is ONE_LEFT times the next block's, its follow-up after a "no" is the
# colour whose blocks left hold most of M_p (a yes/no person answers a colour without
# doubt), and any pick is a block's centre, never M_p's argmax on what the ruled-out disks
# left, nor a block whose centre was ruled out. On the same 311 training cases: 98.71% with 1.37
# questions (without that last guard 99.04%; ONE_LEFT 10: 98.07%, 1.29; 5: 96.78%, 1.20). A
# person who never says "no" (the truthful simulator) is untouched.
ONE_LEFT = 20.0


def confident(m_p, m_u) -> bool:
    """M_p's peak holds CONFIDENT_SHARE of an ideal map's share and the MC-dropout
    uncertainty M_u (eq. 5) stays below MAX_UNCERTAINTY everywhere."""
    return (float(peak_share(torch.as_tensor(m_p).float())[0]) >= CONFIDENT_SHARE
            and float(torch.as_tensor(m_u).max()) <= MAX_UNCERTAINTY)


class NeverStop:
    """Ask until the question limit: the paper's one-question protocol."""

    def __call__(self, robot, command, m_p, m_u) -> bool:
        return False

    def __repr__(self) -> str:
        return "NeverStop()"


class ConfidentStop:
    """Stop asking once ``confident(M_p, M_u)`` holds."""

    def __call__(self, robot, command, m_p, m_u) -> bool:
        return confident(m_p, m_u)

    def __repr__(self) -> str:
        return "ConfidentStop()"


def known_kinds(command: str, answered=(), vocabulary: Vocabulary = PAPER) -> set[str]:
    """Kinds of attribute whose answer the robot already knows: the colour once the command
    names one (the block has one colour), the position once a position question was
    answered (the simulator gives the same word again). Asking those is pointless."""
    known = {"colour"} if command_kinds(command, vocabulary)["colour"] else set()
    return known | {"position" for q in answered if q in vocabulary.positions}


ACTIONS = ("pick", "ask", "refuse")


@dataclass(frozen=True)
class Decision:
    """What the robot does next (``Policy.decide``): ``action`` is "pick", "ask" or
    "refuse"; ``question`` the label asked (else None); ``say`` the robot's sentence;
    ``point`` the pixel picked (column, row; else None); ``colour`` the colour it sees no
    block of (refusals only)."""
    action: str
    question: str | None
    say: str
    point: tuple[float, float] | None = None
    colour: str | None = None


@dataclass
class Policy:
    """How the robot acts on a command: ``chooser`` (``choosers``) ranks the questions,
    ``stop(robot, command, M_p, M_u)`` says when to stop asking, at most ``max_questions``
    are asked, "This one?" only with ``confirm``, and with ``skip_known`` no question of a
    kind whose answer is known (``known_kinds``). With ``refuse`` (an
    ``impossible.RefuseAbsentColour``) it refuses a command naming a colour it sees no
    block of. When it may not ask, it picks M_p's argmax."""
    chooser: object
    stop: object = NeverStop()
    max_questions: int = 1
    confirm: bool = True
    skip_known: bool = False
    refuse: object = None

    def __post_init__(self):
        if not hasattr(self.chooser, "rank"):
            raise TypeError(f"a policy's chooser must have a rank() method (see choosers), got "
                            f"{type(self.chooser).__name__}")
        if not isinstance(self.max_questions, int) or self.max_questions < 0:
            raise ValueError(f"max_questions must be a whole number >= 0, got {self.max_questions!r}")
        if self.refuse is not None and not hasattr(self.refuse, "absent"):
            raise TypeError(f"a policy's refuse must have an absent() method (see impossible), "
                            f"got {type(self.refuse).__name__}")

    @property
    def name(self) -> str:
        return self.chooser.name

    def ranking(self, robot, command: str, m_p, m_u) -> list[str]:
        """Every question label, best first, by the policy's chooser."""
        return self.chooser.rank(robot, command, m_p, m_u)

    def wants_to_stop(self, robot, command: str, m_p, m_u, asked=(), denied=()) -> bool:
        """Stop asking: the limit is reached (``question_limit``: each question answered "no",
        ``denied``, lets the robot ask once more), or the stopping rule says it is sure."""
        return len(asked) >= self.question_limit(denied) or bool(self.stop(robot, command, m_p, m_u))

    def question_limit(self, denied=()) -> int:
        """How many questions the robot may ask: ``max_questions``, and one more for each
        question answered "no" (``denied``), up to MAX_AFTER_NO."""
        return min(self.max_questions + len(denied), max(self.max_questions, MAX_AFTER_NO)) \
            if self.max_questions else 0

    def may_ask(self, q: str, command: str, vocabulary: Vocabulary = PAPER, answered=()) -> bool:
        """May the policy ask ``q`` on ``command`` (whatever was asked before)? "This one?"
        only if it ``confirm``s; another question only if it repeats no command word and,
        with ``skip_known``, is of no kind whose answer is known (``known_kinds`` of the
        questions ``answered``)."""
        if q == "this":
            return self.confirm
        skip = known_kinds(command, answered, vocabulary) if self.skip_known else set()
        return not repeats(q, command, vocabulary) and vocabulary.kind(q) not in skip

    def next_question(self, robot, command: str, m_p, m_u, asked=(), answered=None) -> str | None:
        """The best question to ask now: one the policy ``may_ask`` (the questions
        ``answered``, default ``asked``, say which kinds are known) and not ``asked``
        already; None if none is left."""
        answered = asked if answered is None else answered
        return next((q for q in self.ranking(robot, command, m_p, m_u)
                     if q not in asked and self.may_ask(q, command, robot.vocabulary, answered)),
                    None)


    def decide(self, robot, command: str, m_p, m_u, asked=(), denied=(), unanswered=(),
               ruled_out=()) -> Decision:
        """The next step on ``command`` (M_p, M_u its maps on the robot's image), after
        the questions ``asked`` (those ``denied`` answered "no", those ``unanswered`` with
        an answer it did not follow; the colours ``ruled_out`` are not asked about): refuse
        the command if it names a colour the robot sees no block of (at every turn); else
        ask ``next_question`` unless the policy stops (``wants_to_stop``); else pick M_p's
        argmax."""
        if not isinstance(command, str) or not command.strip():
            raise ValueError(f"a command must be a non-empty str, got {command!r}")
        refused = self.refusal(robot, command)
        if refused is not None:
            return refused
        if not self.wants_to_stop(robot, command, m_p, m_u, asked, denied):
            q = self.next_question(robot, command, m_p, m_u, asked=(*asked, *ruled_out),
                                   answered=[a for a in asked if a not in denied
                                             and a not in unanswered])
            if q is not None:
                return Decision("ask", q, question_text(q, robot.vocabulary))
        x, y = robot.point(m_p)
        return Decision("pick", None, pick_text(x, y), point=(x, y))

    def respond(self, robot, heard: Heard, asked=()):
        """What the robot does on a whole dialogue (``exclusion.hear``): (Decision, M_p,
        M_u), the maps with what the person ruled out removed (``exclusion``; a refusal
        gives the command's own). Besides
        ``decide``, a policy that refuses refuses a command it cannot read, one naming a
        colour no block has (in the command or an answer), a scene with no blocks, and "the
        red or blue block" with neither; any policy refuses when every block is ruled out; a
        doubted word ("bed") is asked about first; a command with words it did not follow
        (``Heard.unread``) gets a question before any pick, as does an answer it did not
        follow (``_ask_instead``); a block named through others or by rank is resolved over
        the blocks it sees (``_relation_step``); "yes" to "This one?" picks; once a question
        was answered "no", the robot picks or asks about the blocks left (``_one_left``,
        ``_colour_left``), and a pick on a command that rules blocks out ("not the blue
        one") is a block left's."""
        vocab = robot.vocabulary
        if self.refuse is not None:
            said = self._refused_words(robot, heard)
            if said is not None:
                return Decision("refuse", None, said), *robot.heatmaps(heard.command)
            there = [c for c in heard.alternatives if self.refuse.absent(robot, c) is None]
            if len(there) == 1:  # "the red or blue block" with no red one: the blue block
                heard = replace(heard, command=f"{heard.command} {there[0]}", alternatives=())
        m_p, m_u, left = ruled_out_maps(robot, heard)
        if left < NOTHING_LEFT:
            return Decision("refuse", None, ALL_RULED_OUT), m_p, m_u
        if heard.confirmed:
            x, y = robot.point(m_p)
            return Decision("pick", None, pick_text(x, y), point=(x, y)), m_p, m_u
        for _, attr in heard.doubtful:
            q = PLACE_LABEL.get(attr, attr)
            if q in vocab and q not in asked and len(asked) < max(self.max_questions, 1) \
                    and self.max_questions:
                return Decision("ask", q, question_text(q, vocab)), m_p, m_u
        if (heard.unread and not asked) or heard.unanswered:  # nothing unread decides a pick
            return self._ask_instead(robot, heard, m_p, m_u, asked), m_p, m_u
        if heard.relation is not None:
            return self._relation_step(robot, heard, m_p, m_u, asked)
        d = self.decide(robot, heard.command, m_p, m_u, asked, heard.denied, heard.not_answered,
                        [w for w, _ in heard.excluded if w in vocab.colours])
        if d.action != "refuse" and (heard.denied or heard.excluded):  # blocks ruled out
            last_no = bool(asked) and asked[-1] in heard.denied
            if last_no or d.action == "pick":
                left = blocks_left(robot, m_p)
                picked = self._one_left(robot, left, m_p, m_u, must=d.action == "pick")
                if picked is not None:
                    return picked
                if d.action == "ask":  # here last_no holds
                    q = self._colour_left(robot, heard.command, left, asked)
                    if q is not None:
                        return Decision("ask", q, question_text(q, vocab)), m_p, m_u
        return d, m_p, m_u

    def _ask_instead(self, robot, heard: Heard, m_p, m_u, asked=()) -> Decision:
        """The step on a command the robot did not follow (``Heard.unread``), before any
        answer, or after an answer it did not follow (``Heard.unanswered``): it asks, never
        picks. First the colour of the block its ``guess`` points at ("Green one?": a yes
        names the block, a no rules it out), else its chooser's next question; it refuses
        (NOT_FOLLOWED) when it may ask no more."""
        if len(asked) >= self.question_limit(heard.denied):
            return Decision("refuse", None, NOT_FOLLOWED)
        q = self._guessed_colour(robot, heard.guess, asked) if heard.guess is not None else None
        if q is None:
            q = self.next_question(robot, heard.command, m_p, m_u, asked=asked,
                                   answered=[a for a in asked if a not in heard.denied
                                             and a not in heard.not_answered])
        if q is None:
            return Decision("refuse", None, NOT_FOLLOWED)
        return Decision("ask", q, question_text(q, robot.vocabulary))

    def _guessed_colour(self, robot, guess: Heard, asked=()) -> str | None:
        """The colour of the block nearest M_p's argmax for ``guess`` (what the command said
        were every word read), if the robot sees blocks and did not ask it yet."""
        blocks = seen_blocks(robot)
        g_p, _, left = ruled_out_maps(robot, guess)
        if not blocks or left <= 0 or float(g_p.max()) <= 0:
            return None
        x, y = robot.point(g_p)
        _, colour = min(((bx - x) ** 2 + (by - y) ** 2, c) for bx, by, c in blocks)
        return colour if colour in robot.vocabulary and colour not in asked else None

    def _colour_left(self, robot, command: str, left, asked=()) -> str | None:
        """After a "no": the colour question whose blocks ``left`` (``exclusion.blocks_left``)
        hold the most of M_p, when the command names no colour yet and that colour was not
        asked; else None."""
        vocab = robot.vocabulary
        if command_kinds(command, vocab)["colour"]:
            return None
        mass = {}
        for share, _, _, colour in left:
            mass[colour] = mass.get(colour, 0.0) + share
        free = [(m, c) for c, m in mass.items() if c not in asked and m > 0]
        return max(free)[1] if free else None

    def _one_left(self, robot, left, m_p, m_u, must: bool = False):
        """Once blocks are ruled out: (pick Decision, M_p, M_u) of the first of the blocks ``left``
        (``exclusion.blocks_left``) when its share of M_p is ONE_LEFT times the next block's,
        or when the robot picks anyway (``must``); else None. The pick is that block's centre:
        M_p becomes F_T's map of "pick up the <its colour> block" within the block's disk and
        outside every ruled-out cell (M_u kept to the same cells). When it must pick but no
        block holds NOTHING_LEFT of what is left of M_p (the rest lies off every block), or
        no cell is left to pick, it refuses; a robot that sees no block at all
        (``exclusion.seen_blocks``) picks M_p's argmax as before."""
        nothing = Decision("refuse", None, ALL_RULED_OUT), m_p, m_u
        if not left or left[0][0] <= 0:
            return nothing if must and seen_blocks(robot) else None
        second = left[1][0] if len(left) > 1 else 0.0
        if not must and left[0][0] < ONE_LEFT * second:
            return None
        if left[0][0] < NOTHING_LEFT:
            return nothing
        _, x, y, colour = left[0]
        return _block_pick(robot, x, y, colour, m_p, m_u) or nothing

    def _relation_step(self, robot, heard: Heard, m_p, m_u, asked=()):
        """(Decision, M_p, M_u) on a command naming its block through others or by rank
        (``relations.resolve`` over ``exclusion.seen_blocks``, with the colours the command
        and the answers want and those ruled out): the block's centre when one block fits;
        else the colour of a block in question, while colours tell them apart and the robot
        may ask; else a refusal saying why."""
        vocab = robot.vocabulary
        wanted = [w for w in heard.command.split() if w in vocab.colours]
        excluded = [w for w, _ in heard.excluded if w in vocab.colours]
        found = resolve(heard.relation, distinct_blocks(robot), wanted, excluded)
        if found.block is not None:
            x, y, colour = found.block  # within half the blocks' spacing: its own peak
            picked = _block_pick(robot, x, y, colour, m_p, m_u, SEPARATION_PX / 2)
            if picked is not None:
                return picked
        colours = list(dict.fromkeys(c for _, _, c in found.candidates))
        if len(colours) > 1 and len(asked) < self.question_limit(heard.denied):
            q = next((c for c in colours if c in vocab and c not in asked), None)
            if q is not None:
                return Decision("ask", q, question_text(q, vocab)), m_p, m_u
        return Decision("refuse", None, found.reason or UNCLEAR), m_p, m_u

    def _refused_words(self, robot, heard: Heard) -> str | None:
        """Why a refusing policy refuses ``heard`` before any map is read, or None."""
        if heard.foreign:
            return "I can't read the command. Say it like 'pick up the red block'."
        if heard.other_colours:
            return refusal_text(heard.other_colours[0])
        scores = colour_scores(robot)
        if max(scores.values()) < self.refuse.tau:
            return "I see no blocks."
        if heard.alternatives and all(scores[c] < self.refuse.tau for c in heard.alternatives):
            return refusal_text(" or ".join(heard.alternatives))
        return None

    def refusal(self, robot, command: str) -> Decision | None:
        """The refusal of ``command`` if the policy refuses and it names a colour the robot
        sees no block of (``impossible``), else None."""
        colour = self.refuse.absent(robot, command) if self.refuse is not None else None
        return Decision("refuse", None, refusal_text(colour), colour=colour) if colour else None


def _block_pick(robot, x: float, y: float, colour: str, m_p, m_u, radius_px: float | None = None):
    """(pick Decision, M_p, M_u) at the centre of the seen block at (x, y) of ``colour``:
    M_p becomes F_T's map of "pick up the <colour> block" within the block's disk (of
    ``radius_px``, default ``exclusion.RULED_OUT_PX``) and outside every ruled-out cell (M_u
    kept to the same cells); None when no cell is left."""
    keep = disk(x, y, radius_px) & kept_cells(m_p)
    canonical = robot.canonical_maps()[question_labels(robot.vocabulary).index(colour)]
    m_p = canonical.float().clamp_min(0).masked_fill(~keep, 0.0)
    if float(m_p.max()) <= 0:
        return None
    m_u = torch.as_tensor(m_u).masked_fill(~keep, 0.0)
    x, y = robot.point(m_p)
    return Decision("pick", None, pick_text(x, y), point=(x, y)), m_p, m_u


def pick_text(x: float, y: float) -> str:
    """What the robot says when it picks: ``"Picking the block at (37, 99)."``."""
    return f"Picking the block at ({x:.0f}, {y:.0f})."


def one_question(chooser) -> Policy:
    """The paper's protocol: one question ("This one?" included), whatever the maps say."""
    return Policy(chooser, NeverStop(), max_questions=1, confirm=True, skip_known=False)


def multi_turn(chooser, stop=None, max_questions: int = MAX_QUESTIONS) -> Policy:
    """A dialogue: ask until ``stop`` (default ``ConfidentStop``) or ``max_questions``,
    never "This one?", never a kind whose answer is known."""
    return Policy(chooser, stop if stop is not None else ConfidentStop(), max_questions,
                  confirm=False, skip_known=True)


def ask_or_act(chooser, grounded: GroundedChooser, tau: float) -> Policy:
    """Calibrated ask-or-act: act at once when ``act_score`` <= ``tau``, else ask one question."""
    return Policy(chooser, CalibratedStop(grounded, tau), max_questions=1, confirm=True,
                  skip_known=False)


def with_refusal(policy: Policy, tau: float | None = None) -> Policy:
    """``policy`` that also refuses impossible commands (``impossible``), at ``tau``
    (default the shipped threshold, ``weights.refusal_threshold``)."""
    tau = refusal_threshold()["tau"] if tau is None else tau
    return replace(policy, refuse=RefuseAbsentColour(tau))


def shipped_policy(fq: FQChooser | None = None, grounded: GroundedChooser | None = None) -> Policy:
    """The default policy, the best measured (docs/results.md): F_Q x grounded asking while
    calibrated ask-or-act at the shipped threshold (level 0.985) would not act, the answered
    command judged again after each answer (``multi_turn``, at most MAX_QUESTIONS), refusing
    commands that name a colour it sees no block of (the shipped refusal threshold)."""
    grounded = grounded if grounded is not None else GroundedChooser()
    chooser = CombinedChooser(fq if fq is not None else FQChooser(), grounded)
    return with_refusal(multi_turn(chooser, CalibratedStop(grounded, act_threshold()["tau"])))


#: The policies ``predict --policy`` offers, by name (``named_policy``).
POLICY_NAMES = ("shipped", "ask-once", "one-question", "fq", "act")


def named_policy(name: str) -> Policy:
    """``shipped``: the default (``shipped_policy``); ``ask-once``: calibrated ask-or-act
    with at most one question, refusing impossible commands (the default before follow-up
    questions); ``one-question``: the paper's protocol with F_Q x grounded (always one
    question); ``fq``: the paper's protocol with F_Q alone; ``act``: never asks, and
    refuses only a command it did not follow (T2P)."""
    if name not in POLICY_NAMES:
        raise ValueError(f"unknown policy {name!r} (choose {', '.join(POLICY_NAMES)})")
    if name == "shipped":
        return shipped_policy()
    if name == "fq":
        return one_question(FQChooser())
    grounded = GroundedChooser()
    combined = CombinedChooser(FQChooser(), grounded)
    if name == "one-question":
        return one_question(combined)
    if name == "act":
        return Policy(combined, max_questions=0)
    return with_refusal(ask_or_act(combined, grounded, act_threshold()["tau"]))
