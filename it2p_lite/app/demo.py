"""``python -m it2p_lite demo``: the whole loop on one test image. F_T's heatmaps for an
ambiguous command, the policy's question (``interaction.policy``: F_Q x grounded, asked
when ask-or-act says the command does not name one block), the answer (from the
simulator, or typed with --ask, asked again until it is understood), the new heatmaps, and
Baxter picking the chosen block in Meshcat; the dialogue is printed and the figures and the
scene are written to figures/, all at the end: a run replaces the last run's OUTPUTS
together, and an interrupted one leaves them as they were.

Uses every layer: ``interaction`` (the robot, its policy, the simulator) and ``pick``.
"""
from __future__ import annotations

import os
import shutil
import sys
import tempfile
import time
from contextlib import contextmanager
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from .. import data as D
from .. import heatmaps
from ..interaction.exclusion import heard_command, with_answer
from ..interaction.policy import Policy, shipped_policy
from ..interaction.robot import Robot
from ..interaction.simulator import answer, extend_command, question_text
from ..language import tokenize
from ..negation import NO, YES
from ..pick import kinematics as R
from ..pick import scene as S
from ..infra.printable import printable
from ..settings import torch_threads
from .arguments import MAX_SAMPLES, add_threads, command_threads, mc_samples, writable_folder
from ..vocabulary import PAPER

DEFAULT_IMAGE = 76
DEFAULT_COMMAND = "pick up the left block"
OUTPUTS = ("demo_heatmaps.png", "demo_scene.png", "demo_scene.html")  #: what a run writes


@dataclass
class DemoResult:
    image: int
    command: str             #: the command after the answer
    question: str | None     #: the label asked, or None: the robot acted at once
    answer: str
    pixel: tuple             #: the pixel F_T chose (x column, y row)
    point: np.ndarray        #: its table point (m)
    arm: str | None          #: None: it refused the command
    block: int | None        #: index into ds.blocks(image) of the block picked, if any
    success: bool | None     #: the intended block was picked (None: nobody said which)
    figures: list


def _case(ds: D.Dataset, image: int, command: str):
    """The simulator case for ``command`` on ``image`` (its first intended block), or a case
    made from an unambiguous command's target, or None."""
    for c in ds.simulator.get(image, []):
        if c.text == command:
            return c
    for c in ds.commands.get(image, []):
        if c.text == command:
            return D.SimulatorCase(image, command, c.x, c.y, "", "")
    return None


#: The colours and places of the questions: an answer names one, or starts with yes or no.
KNOWN_WORDS = {w for q in PAPER for w in q.words}
PLACES = tuple(dict.fromkeys(w for label in PAPER.positions for w in PAPER.words(label)))
UNDERSTOOD = (f"yes, no, a colour ({', '.join(PAPER.colours)}) or a place "
              f"({', '.join(PLACES)})")


def _ask(question: str, say, listen) -> str:
    """The user's answer to ``question``, asked again until it starts with yes or no or
    names a colour or place (KNOWN_WORDS); a ValueError if the input ends first."""
    while True:
        try:
            reply = listen("User: ").strip()
        except EOFError:
            raise ValueError("demo --ask: the input ended before an answer the robot "
                             f"understands ({UNDERSTOOD})") from None
        if listen is input and not sys.stdin.isatty():
            print(printable(reply))   # piped in: show it, as a terminal would have
        words = tokenize(reply)
        if words and (words[0] in YES or words[0] in NO or words[:1] == ["not"]
                      or KNOWN_WORDS.intersection(words)):
            return reply
        say(f"Robot: Sorry, I understand {UNDERSTOOD}. {question_text(question)}")


@contextmanager
def _staged(figures: Path):
    """A temporary folder in ``figures`` for the run's OUTPUTS, moved in when the block
    ends: each one written replaces the old file, each one not written removes the previous
    run's. Interrupted, the block leaves ``figures`` as it was."""
    stage = Path(tempfile.mkdtemp(prefix=".demo-", dir=figures))
    try:
        yield stage
        for name in OUTPUTS:
            if (stage / name).exists():
                os.replace(stage / name, figures / name)
            else:
                (figures / name).unlink(missing_ok=True)
    finally:
        shutil.rmtree(stage, ignore_errors=True)


def plot_heatmaps(image, before, after, command, new_command, pixel, path) -> Path:
    """The image, then M_p and M_u before and after the answer (2 x 3 panels)."""
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(2, 3, figsize=(10, 6.6))
    for row, (maps, text) in enumerate(((before, command), (after, new_command))):
        ax[row, 0].imshow(image)
        ax[row, 0].set_title(text, fontsize=9)
        for k, (m, name, cmap) in enumerate(((maps[0], "M_p", "magma"), (maps[1], "M_u", "viridis")), 1):
            ax[row, k].imshow(np.asarray(m), cmap=cmap, vmin=0)
            ax[row, k].set_title(f"{name} ({'before' if row == 0 else 'after'} the answer)", fontsize=9)
    ax[1, 0].plot(*pixel, "o", mfc="none", mec="w", ms=18, mew=3)
    for a in ax.flat:
        a.axis("off")
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=80)
    plt.close(fig)
    return path


def scene_strip(sc, traj, block, png, size=(400, 300)) -> Path:
    """Three snapshots side by side: pre-grasp, fingers closed, lifted."""
    import cv2
    frames = [traj.phases.index("descend") - 1, len(traj.phases) - 1 - traj.phases[::-1].index("close"),
              len(traj.phases) - 1]
    shots = []
    for k in frames:
        sc.set_configuration(traj.q[k], {} if block is None else {block: traj.block[k]})
        shots.append(D.read_image(sc.snapshot(Path(png).with_suffix(f".{k}.png"), size=size))[:, :, ::-1])
        Path(png).with_suffix(f".{k}.png").unlink()
    cv2.imwrite(str(png), np.hstack(shots))
    return Path(png)


def run(image: int | None = None, command: str | None = None, ask: bool = False,
        samples: int = 100, figures="figures", browser: bool = True, ds: D.Dataset | None = None,
        say=print, listen=input, policy: Policy | None = None) -> DemoResult:
    """Play the demo; ``say`` prints a line, ``listen(prompt)`` reads the user's answer;
    ``policy``: how the robot asks (default ``interaction.policy.shipped_policy()``)."""
    policy = policy if policy is not None else shipped_policy()
    ds = ds or D.load_dataset()
    image = DEFAULT_IMAGE if image is None else image
    if image not in ds.commands:
        raise ValueError(f"no image {image} in the dataset (0-{D.N_IMAGES - 1})")
    if command is None:
        cases = ds.simulator.get(image, [])
        command = DEFAULT_COMMAND if image == DEFAULT_IMAGE else (cases[0].text if cases else None)
        if command is None:
            raise ValueError(f"image {image} has no ambiguous simulator case: give --command")
    case = _case(ds, image, command)
    if case is None and not ask:
        raise ValueError(f"the simulator knows no intended block for {command!r} on image "
                         f"{image}: answer the robot yourself with --ask")
    figures = Path(figures)
    try:
        figures.mkdir(parents=True, exist_ok=True)
        tempfile.TemporaryDirectory(dir=figures).cleanup()
    except OSError as e:
        raise ValueError(f"figures folder {printable(figures)}: cannot write there "
                         f"({e.strerror})") from None
    robot = Robot(samples=samples)
    im = ds.image(image)
    robot.look(im)
    blocks = ds.blocks(image)
    say(f"(image {image}: {', '.join(f'{b.colour} at ({b.x:.0f}, {b.y:.0f})' for b in blocks)})")
    say(f"User: {printable(command)}")
    heard = heard_command(command)
    step, m_p, m_u = policy.respond(robot, heard, asked=[])
    first = (m_p, m_u)
    if step.action == "refuse":  # a colour it sees no block of: no question, no pick
        return _refused(step, robot, im, first, command, command, figures, image, say)
    asked, reply, ok = [], "", True
    while step.action == "ask":  # the policy's questions: one, or more after a "no"
        question = step.question
        asked.append(question)
        say(f"Robot: {question_text(question)}")
        if ask:
            reply = _ask(question, say, listen)
            heard = with_answer(heard, question, reply)
        else:  # the paper's simulator: its answer's words appended, as in the table
            valid = ds.questions("ambiguous", image).get(command) or ds.questions("certain", image).get(command, [])
            ans = answer(case, question, heard.command, valid, pointed=robot.point(m_p))
            reply = ans.text or f"(no answer: {ans.reason})"
            say(f"User: {reply}")
            ok = ans.ok
            if not ans.ok:
                break
            heard = replace(heard, confirmed=True) if ans.done else \
                replace(heard, command=extend_command(heard.command, ans))
        step, m_p, m_u = policy.respond(robot, heard, asked=asked)
        if step.action == "refuse":
            return _refused(step, robot, im, first, command, heard.command, figures, image, say,
                            asked[0], reply)
    question, new_command, after = (asked[0] if asked else None), heard.command, (m_p, m_u)
    pixel = robot.point(after[0])
    camera = R.Camera()
    point = camera.pixel_to_table(*pixel)
    dist = [np.hypot(b.x - pixel[0], b.y - pixel[1]) for b in blocks]
    k = int(np.argmin(dist)) if blocks else None
    picked = k if k is not None and heatmaps.is_success(*pixel, blocks[k].x, blocks[k].y) else None
    # a block within the paper's success radius of the pixel counts as grasped
    traj = R.pick_trajectory(point, block=None if picked is None else
                             camera.pixel_to_table(blocks[picked].x, blocks[picked].y),
                             catch=np.inf if picked is not None else None)
    what = f"the {blocks[picked].colour} block" if picked is not None else "a spot with no block"
    say(f"Robot: picking up {what} at pixel ({pixel[0]:.0f}, {pixel[1]:.0f}), table point "
        f"({point[0]:.3f}, {point[1]:.3f}) m, with the {traj.arm} arm.")
    success = None if case is None else (ok and heatmaps.is_success(*pixel, case.x, case.y))
    if success is not None:
        say(f"({'the intended block' if success else 'not the intended block'}: "
            f"{case.colour or 'target'} at ({case.x:.0f}, {case.y:.0f}))")
    with _staged(figures) as stage:
        plot_heatmaps(im, first, after, command, new_command, pixel,
                      stage / "demo_heatmaps.png")
        if browser:
            try:
                sc = S.Scene(camera=camera)
                sc.draw([(b.colour, (b.x, b.y)) for b in blocks], traj.q[0])
                sc.look_at_pick(point, traj.arm)
                if S.chromium() is None:
                    say("(no scene snapshot: Chromium is not installed (apt-get install "
                        "chromium); the heatmaps and the scene's HTML are still written)")
                else:
                    scene_strip(sc, traj, picked, stage / "demo_scene.png")
                sc.play(traj, picked)
                (stage / "demo_scene.html").write_text(sc.html(controls=True), encoding="utf-8")
            except S.SceneError as e:
                say(f"(no scene snapshot: {e}; the heatmaps are still written)")
            finally:
                S.stop_all()
        written = [figures / name for name in OUTPUTS if (stage / name).exists()]
    return DemoResult(image, new_command, question, reply, pixel, point, traj.arm, picked,
                      success, written)


def _refused(step, robot, im, first, command, new_command, figures, image, say,
             question=None, reply="") -> DemoResult:
    """The robot refuses: it says why, draws the maps, and picks nothing."""
    say(f"Robot: {step.say}")
    pixel = robot.point(first[0])
    with _staged(figures) as stage:
        plot_heatmaps(im, first, first, command, new_command, pixel, stage / "demo_heatmaps.png")
        written = [figures / name for name in OUTPUTS if (stage / name).exists()]
    return DemoResult(image, new_command, question, reply, pixel, R.Camera().pixel_to_table(*pixel),
                      None, None, None, written)


def add_arguments(p) -> None:
    p.add_argument("--image", type=int, default=None, help="dataset image (default 76)")
    p.add_argument("--command", default=None,
                   help='the command (default: "pick up the left block" on image 76, else '
                        "the image's first ambiguous simulator case)")
    p.add_argument("--ask", action="store_true", help="type the answer yourself (stdin)")
    p.add_argument("--samples", type=mc_samples, default=100,
                   help=f"MC-dropout samples T (default 100, at most {MAX_SAMPLES})")
    p.add_argument("--figures", type=writable_folder, default="figures")
    p.add_argument("--no-scene", action="store_true", help="skip Meshcat and Chromium")
    add_threads(p)


def main(args) -> int:
    with torch_threads(command_threads(args)):
        return _main(args)


def _main(args) -> int:
    t0 = time.time()
    res = run(args.image, args.command, args.ask, args.samples, args.figures,
              browser=not args.no_scene)
    for p in res.figures:
        print(f"wrote {printable(p)}")
    print(f"({time.time() - t0:.0f} s)")
    return 0
