"""The answering simulator of the paper (Sec. IV-C; rules in DATASET.md), which plays the
human for the 265 ambiguous test cases: it answers the robot's question about the block
it meant, and its answer's words are appended to the command.

Introduced in lesson 06 (``notebooks/06_interactive_loop.ipynb``).
"""
from __future__ import annotations

from dataclasses import dataclass

from .. import data as D
from ..language import tokenize
from ..vocabulary import PAPER, Vocabulary


def repeats(label: str, command: str, vocabulary: Vocabulary = PAPER) -> bool:
    """Would asking ``label`` repeat a word of ``command`` (the simulator refuses those)?"""
    return bool(set(vocabulary.words(label)) & set(tokenize(command)))


def question_text(label: str, vocabulary: Vocabulary = PAPER) -> str:
    """How the robot asks: ``"upperright"`` -> ``"Upper right one?"``."""
    return vocabulary.text(label)


@dataclass
class Answer:
    """What the simulated human says: ``words`` to append, or the end of the case."""
    question: str
    words: list[str]
    text: str            #: the answer as said ("yes", "purple", "lower left", ...)
    ok: bool             #: False: the case has failed
    done: bool = False   #: True: no more network runs ("This one?" ends the case)
    reason: str = ""

    @property
    def refused(self) -> bool:
        """The simulator refused the question: not valid for the command, or repeating it
        (a "no" to "This one?" fails the case too, but the question itself was fine)."""
        return not self.ok and not self.text


def answer(case: D.SimulatorCase, question: str, command: str, valid: list[str],
           pointed: tuple[float, float] | None = None, vocabulary: Vocabulary = PAPER) -> Answer:
    """Answer ``question`` for ``case`` given the current ``command`` and the questions
    ``valid`` for the original command (``question_ambiguous``). ``pointed`` is the pixel
    the robot would pick now (needed for "This one?")."""
    if question not in vocabulary:
        raise ValueError(f"unknown question {question!r}")
    if question not in valid:
        return Answer(question, [], "", False, True, "not a question that resolves this command")
    qwords = vocabulary.words(question)
    if repeats(question, command, vocabulary):
        return Answer(question, [], "", False, True, "repeats what the command already says")
    if question == "this":
        if pointed is None:
            raise ValueError("'This one?' needs the pixel the robot points at")
        hit = D.is_success(pointed[0], pointed[1], case.x, case.y)
        return Answer(question, [], "yes" if hit else "no", hit, True,
                      "" if hit else "the robot pointed at another block")
    if vocabulary.kind(question) == "colour":
        said = "yes" if question == case.colour else case.colour
        return Answer(question, [case.colour], said, True)
    positions = case.position.split()
    if question in positions:
        return Answer(question, list(qwords), "yes", True)
    words = vocabulary.words(positions[0])
    return Answer(question, list(words), " ".join(words), True)


def extend_command(command: str, ans: Answer) -> str:
    """The command with the answer's words appended (the paper's C + answer)."""
    return " ".join([command.strip(), *ans.words]) if ans.words else command.strip()
