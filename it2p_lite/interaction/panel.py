"""A dialogue with the robot that a person drives: pick a test image, type a command, answer
the robot's questions by clicking. ``Conversation`` holds the logic and works from plain
Python calls (tests drive it that way); ``Panel`` puts ipywidgets buttons around it.

Introduced in lesson 07 (``notebooks/07_beyond_the_paper.ipynb``).
"""
from __future__ import annotations

import io
from dataclasses import dataclass, field

import torch

from .. import data as D
from ..reading import read_command
from ..vocabulary import PAPER
from .policy import Policy, pick_text, shipped_policy

#: The answers a person can click: yes / no, a colour, or a position.
ANSWERS = ["yes", "no", *PAPER.colours, *PAPER.positions]


class ConversationError(ValueError):
    """An action that does not fit the conversation's state (says what to do instead)."""


@dataclass
class Turn:
    command: str
    point: tuple[float, float]
    question: str | None = None   #: the label asked after this turn's maps, or None: picked
    answer: str | None = None


@dataclass
class Conversation:
    """Robot + one image + one command, turn by turn, under ``policy`` (default
    ``policy.shipped_policy()``): its chooser picks the questions, its stopping rule and
    question limit say when the robot picks, and ``Policy.decide`` whether it refuses a
    command naming a colour it sees no block of ("I see no red block.")."""
    robot: object
    policy: Policy | None = None
    turns: list[Turn] = field(default_factory=list)
    image: int | None = None
    done: bool = False

    def __post_init__(self):
        if self.policy is None:
            self.policy = shipped_policy()

    def look(self, image: int, ds: D.Dataset) -> None:
        """Show the robot test image ``image`` (an id of ``ds``)."""
        if image not in ds.commands and image not in ds.simulator:
            raise ConversationError(f"no image {image} in the dataset")
        self.robot.look(ds.image(image))
        self.image, self.turns, self.done = image, [], False

    def command(self, text: str) -> str:
        """Start with the person's command, as ``reading.read_command`` reads it; returns
        what the robot says (first what it had to guess: "I read 'bule' as blue.")."""
        if self.image is None:
            raise ConversationError("choose an image first (look)")
        if not text or not text.strip():
            raise ConversationError("type a command, e.g. 'pick up the left block'")
        try:
            reading = read_command(text)
        except ValueError as e:
            raise ConversationError(f"{e}; type a command, e.g. 'pick up the left block'") from None
        self.turns, self.done, self._said = [], False, []
        return " ".join([*reading.notes, self._turn(reading.text)])

    @property
    def waiting(self) -> str | None:
        """The question label the robot waits an answer to, or None."""
        return self.turns[-1].question if self.turns and not self.done else None

    def answer(self, text: str) -> str:
        """The person's answer ("yes", "no", a colour or a position label); returns what
        the robot says next."""
        q = self.waiting
        if q is None:
            raise ConversationError("the robot is not asking anything now; type a command")
        text = text.strip().lower().replace(" ", "")
        if text not in ANSWERS:
            raise ConversationError(f"answer one of: {', '.join(ANSWERS)}")
        self.turns[-1].answer = text
        last = self.turns[-1]
        if q == "this":
            if text == "yes":
                self.done = True
                return f"Picking it at ({last.point[0]:.0f}, {last.point[1]:.0f})."
            if text != "no":  # "This one?" - "no, the red one": take the words given
                return self._turn(" ".join([last.command, *PAPER.words(text)]))
            self._said.append("this")
            return self._ask(last.command, *self._maps)
        words = PAPER.words(q) if text == "yes" else [] if text == "no" else PAPER.words(text)
        if not words:
            self._said.append(q)
            return self._ask(last.command, *self._maps)
        return self._turn(" ".join([last.command, *words]))

    # -------------------------------------------------------------- internals
    def _turn(self, command: str) -> str:
        m_p, m_u = self.robot.heatmaps(command)
        self._maps = (m_p, m_u)
        self.turns.append(Turn(command, self.robot.point(m_p)))
        refused = self.policy.refusal(self.robot, command) if len(self.turns) == 1 else None
        if refused is not None:  # the person's own command names a colour it sees no block of
            self.done = True
            return refused.say
        if self.policy.stop(self.robot, command, m_p, m_u):
            return self._pick()
        return self._ask(command, m_p, m_u)

    def _ask(self, command, m_p, m_u) -> str:
        asked = [t.question for t in self.turns if t.question]
        if len(asked) >= self.policy.max_questions:
            return self._pick()
        told = [t.question for t in self.turns if t.question and t.answer not in (None, "no")]
        q = self.policy.next_question(self.robot, command, m_p, m_u, asked=self._said, answered=told)
        if q is None:
            return self._pick()
        self.turns[-1] = Turn(command, self.turns[-1].point, q)
        return PAPER.text(q)

    def _pick(self) -> str:
        self.done = True
        return pick_text(*self.turns[-1].point)

    @property
    def maps(self):
        """(M_p, M_u) of the last turn."""
        return self._maps


class Panel:
    """ipywidgets around a ``Conversation``: an image menu, a command box, answer buttons,
    and the maps. Every widget's action is also a method (``go``, ``click``)."""

    def __init__(self, robot, ds: D.Dataset, images=None, policy: Policy | None = None):
        import ipywidgets as W
        self.ds, self.conv = ds, Conversation(robot, policy)
        images = list(images if images is not None else ds.test_ids)
        self.image_menu = W.Dropdown(options=images, value=images[0], description="image")
        self.command_box = W.Text(value="pick up the upper block", description="command")
        self.go_button = W.Button(description="Go")
        self.buttons = {a: W.Button(description=a, layout=W.Layout(width="auto")) for a in ANSWERS}
        self.log = W.Output()
        self.view = W.Output()
        self.transcript: list[str] = []
        self.go_button.on_click(lambda _b: self.go())
        for a, b in self.buttons.items():
            b.on_click(lambda _b, a=a: self.click(a))
        self.widget = W.VBox([W.HBox([self.image_menu, self.command_box, self.go_button]),
                              W.HBox(list(self.buttons.values()),
                                     layout=W.Layout(flex_flow="row wrap")),
                              self.view, self.log])
        self._enable(False)

    def go(self) -> str:
        """The "Go" button: the robot looks at the chosen image and hears the command."""
        self.conv.look(self.image_menu.value, self.ds)
        self.transcript = [f"You: {self.command_box.value}"]
        return self._say(self.conv.command(self.command_box.value))

    def click(self, answer: str) -> str:
        """An answer button."""
        self.transcript.append(f"You: {answer}")
        return self._say(self.conv.answer(answer))

    def _say(self, text: str) -> str:
        self.transcript.append(f"Robot: {text}")
        self._enable(self.conv.waiting is not None)
        # widget state only (no output messages to the running cell), so driving the panel
        # from code prints nothing extra and a notebook's stored outputs stay the same
        self.log.outputs = ()
        self.log.append_stdout("\n".join(self.transcript) + "\n")
        self._draw()
        return text

    def _enable(self, on: bool) -> None:
        for b in self.buttons.values():
            b.disabled = not on

    def _draw(self) -> None:
        import matplotlib.pyplot as plt
        from IPython.display import Image
        m_p, m_u = (torch.as_tensor(m).float().numpy() for m in self.conv.maps)
        fig, ax = plt.subplots(1, 3, figsize=(9, 3))
        ax[0].imshow(self.ds.image(self.conv.image))
        ax[0].plot(*self.conv.turns[-1].point, "w+", ms=14, mew=2)
        ax[1].imshow(m_p, cmap="magma")
        ax[2].imshow(m_u, cmap="viridis")
        for a, t in zip(ax, ["image + pick", "M_p", "M_u"]):
            a.set_title(t, fontsize=9)
            a.axis("off")
        png = io.BytesIO()
        fig.savefig(png, format="png", dpi=80, bbox_inches="tight")
        plt.close(fig)
        self.view.outputs = ()
        self.view.append_display_data(Image(data=png.getvalue()))
