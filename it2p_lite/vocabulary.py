"""The questions the robot can ask, defined once (the paper's n_q = 15, Sec. III-B).

Each question has a label ("upperright"), the words its "yes" appends to the command
("upper right"), a kind ("this", "colour" or "position"), the sentence the robot says
("Upper right one?") and its label in a mirrored image (what a left-right or an up-down
flip turns it into). Every module reads the questions from a ``Vocabulary``; network sizes
come from ``len(vocabulary)``. ``Vocabulary.with_question`` makes a larger one, so a new
question type is one entry here (lesson 07 adds one).

Introduced in lesson 05 (``notebooks/05_questions.ipynb``).
"""
from __future__ import annotations

from dataclasses import dataclass

KINDS = ("this", "colour", "position")


@dataclass(frozen=True)
class Question:
    """One question: ``label``, the ``words`` a "yes" appends, its ``kind`` and its label
    after a left-right (``hmirror``) and an up-down (``vmirror``) flip of the image."""
    label: str
    words: tuple[str, ...]
    kind: str
    hmirror: str = ""
    vmirror: str = ""

    def __post_init__(self):
        if self.kind not in KINDS:
            raise ValueError(f"question {self.label!r}: kind must be one of {', '.join(KINDS)}, "
                             f"got {self.kind!r}")
        object.__setattr__(self, "words", tuple(self.words))
        object.__setattr__(self, "hmirror", self.hmirror or self.label)
        object.__setattr__(self, "vmirror", self.vmirror or self.label)

    @property
    def text(self) -> str:
        """How the robot asks it: ``"Upper right one?"``."""
        return " ".join(self.words or ("this",)).capitalize() + " one?"


class Vocabulary:
    """An ordered set of questions; "this" (point and confirm) is always the first."""

    def __init__(self, questions):
        self.questions = tuple(questions)
        labels = [q.label for q in self.questions]
        if not labels or labels[0] != "this" or self.questions[0].kind != "this":
            raise ValueError("a vocabulary starts with the question 'this'")
        if len(set(labels)) != len(labels):
            raise ValueError(f"question labels repeat: {labels}")
        for q in self.questions:
            for m in (q.hmirror, q.vmirror):
                if m not in labels:
                    raise ValueError(f"question {q.label!r}: its mirror {m!r} is not a question")
        self._by_label = {q.label: q for q in self.questions}
        self.labels = tuple(labels)
        self.colours = tuple(q.label for q in self.questions if q.kind == "colour")
        self.positions = tuple(q.label for q in self.questions if q.kind == "position")

    def __len__(self) -> int:
        return len(self.questions)

    def __iter__(self):
        return iter(self.questions)

    def __contains__(self, label) -> bool:
        return label in self._by_label

    def __getitem__(self, label: str) -> Question:
        if label not in self._by_label:
            raise ValueError(f"unknown question {label!r}; the {len(self)} are "
                             f"{', '.join(self.labels)}")
        return self._by_label[label]

    def index(self, label: str) -> int:
        return self.labels.index(self[label].label)

    def words(self, label: str) -> list[str]:
        return list(self[label].words)

    def kind(self, label: str) -> str:
        return self[label].kind

    def text(self, label: str) -> str:
        return self[label].text

    def mirror(self, label: str, horizontal: bool, vertical: bool) -> str:
        """The label of the same question in the image flipped left-right and/or up-down."""
        if horizontal:
            label = self[label].hmirror
        if vertical:
            label = self[label].vmirror
        return label

    def with_question(self, question: Question) -> "Vocabulary":
        """This vocabulary with one more question at the end."""
        return Vocabulary([*self.questions, question])

    def __repr__(self) -> str:
        return f"Vocabulary({', '.join(self.labels)})"


def _position(label, words, h="", v=""):
    return Question(label, tuple(words), "position", h, v)


#: The paper's 15 questions, in DATASET.md's order.
PAPER = Vocabulary([
    Question("this", (), "this"),
    *(Question(c, (c,), "colour") for c in ("red", "yellow", "green", "blue", "purple")),
    _position("upper", ["upper"], v="lower"),
    _position("upperright", ["upper", "right"], "upperleft", "lowerright"),
    _position("right", ["right"], "left"),
    _position("lowerright", ["lower", "right"], "lowerleft", "upperright"),
    _position("lower", ["lower"], v="upper"),
    _position("lowerleft", ["lower", "left"], "lowerright", "upperleft"),
    _position("left", ["left"], "right"),
    _position("upperleft", ["upper", "left"], "upperright", "lowerleft"),
    _position("middle", ["middle"]),
])

QUESTIONS = PAPER.labels      #: the 15 labels
COLOURS = PAPER.colours       #: the 5 colour questions
POSITIONS = PAPER.positions   #: the 9 position questions
#: The label's words, as appended to the command ("upperright" -> ["upper", "right"]).
QUESTION_WORDS = {q.label: list(q.words) for q in PAPER}
