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
from ..language import tokenize
from ..negation import read_answer
from ..vocabulary import PAPER
from .exclusion import heard_command, with_answer
from .policy import Policy, shipped_policy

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
    question limit say when the robot picks, and ``Policy.respond`` whether it refuses a
    command naming a colour it sees no block of ("I see no red block."), at any turn; a
    "no" rules out what was asked (``exclusion``)."""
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
        """Start with the person's command, as ``reading.read_command`` reads it
        (``exclusion.heard_command``); returns what the robot says (first what it had to
        guess or leave out: "I read 'bule' as blue.")."""
        if self.image is None:
            raise ConversationError("choose an image first (look)")
        if not text or not text.strip():
            raise ConversationError("type a command, e.g. 'pick up the left block'")
        try:
            heard = heard_command(text)
        except ValueError as e:
            raise ConversationError(f"{e}; type a command, e.g. 'pick up the left block'") from None
        self.turns, self.done, self._heard, self._asked = [], False, heard, []
        return " ".join([*heard.notes, self._respond()])

    @property
    def waiting(self) -> str | None:
        """The question label the robot waits an answer to, or None."""
        return self.turns[-1].question if self.turns and not self.done else None

    def answer(self, text: str) -> str:
        """The person's answer: a button's ("yes", "no", a colour or a position label) or
        typed ("nope", "no, the purple one", "not that one"); returns what the robot says
        next (first what it did not understand of the answer)."""
        q = self.waiting
        if q is None:
            raise ConversationError("the robot is not asking anything now; type a command")
        label = text.strip().lower().replace(" ", "")
        said = " ".join(PAPER.words(label)) if label in PAPER and label != "this" else text
        read = read_answer(tokenize(said), PAPER.kind(q) if q in PAPER else None)
        if read.polarity is None and not read.words and not read.excluded and not read.other_colours:
            raise ConversationError(f"answer one of: yes, no, {', '.join(ANSWERS[2:])}")
        self.turns[-1].answer = text.strip()
        notes = len(self._heard.notes)
        self._heard = with_answer(self._heard, q, said, PAPER)
        return " ".join([*self._heard.notes[notes:], self._respond()])

    # -------------------------------------------------------------- internals
    def _respond(self) -> str:
        """The policy's next step on the dialogue so far (``Policy.respond``)."""
        d, m_p, m_u = self.policy.respond(self.robot, self._heard, asked=self._asked)
        self._maps = (m_p, m_u)
        self.turns.append(Turn(self._heard.command, self.robot.point(m_p),
                               d.question if d.action == "ask" else None))
        if d.action == "ask":
            self._asked.append(d.question)
        else:
            self.done = True
        return d.say

    @property
    def maps(self):
        """(M_p, M_u) of the last turn."""
        return self._maps


class Panel:
    """ipywidgets around a ``Conversation``: an image menu, a command box, answer buttons,
    and the maps. Every widget's action is also a method (``go``, ``click``)."""

    def __init__(self, robot, ds: D.Dataset, images=None, policy: Policy | None = None):
        import ipywidgets as widgets
        self.ds, self.conv = ds, Conversation(robot, policy)
        images = list(images if images is not None else ds.test_ids)
        self.image_menu = widgets.Dropdown(options=images, value=images[0], description="image")
        self.command_box = widgets.Text(value="pick up the upper block", description="command")
        self.go_button = widgets.Button(description="Go")
        self.buttons = {a: widgets.Button(description=a, layout=widgets.Layout(width="auto")) for a in ANSWERS}
        self.log = widgets.Output()
        self.view = widgets.Output()
        self.transcript: list[str] = []
        self.go_button.on_click(lambda _b: self.go())
        for a, b in self.buttons.items():
            b.on_click(lambda _b, a=a: self.click(a))
        self.widget = widgets.VBox([widgets.HBox([self.image_menu, self.command_box, self.go_button]),
                              widgets.HBox(list(self.buttons.values()),
                                     layout=widgets.Layout(flex_flow="row wrap")),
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
