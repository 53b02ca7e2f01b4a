"""People's phrasing through the command line (``interaction.phrasing_cases``, ``predict``):
each family's first cases on two test images in one ``predict`` run, and the answer cases'
second turn in another. No pick lands on a block the person excluded or only mentioned, no
case ends wrong, and an unreadable line is refused while the batch goes on."""
import json
from collections import defaultdict

from it2p_lite.interaction.phrasing_cases import build_cases, outcome
from helpers import run_cli

IMAGES = (66, 15)
PER_FAMILY = 3


def _predict(tmp_path, name, lines):
    cases, out = tmp_path / f"{name}.jsonl", tmp_path / f"{name}.out.jsonl"
    cases.write_text("".join(json.dumps(x, ensure_ascii=False) + "\n" for x in lines), encoding="utf-8")
    r = run_cli("predict", "--cases", str(cases), "--out", str(out))
    assert r.returncode == 0, r.stderr
    results = [json.loads(line) for line in out.read_text(encoding="utf-8").splitlines()]
    assert len(results) == len(lines)
    return results


def test_each_family_through_the_command_line(dataset, tmp_path):
    chosen = defaultdict(list)
    for case in build_cases(dataset, IMAGES):
        if len(chosen[case.family]) < PER_FAMILY:
            chosen[case.family].append(case)
    cases = [c for family in chosen.values() for c in family]
    assert len(chosen) == 15  # every family
    first = _predict(tmp_path, "first", [{"image": str(dataset.image_path(c.image)),
                                          "command": c.command} for c in cases])
    followed = [(k, c, r["question"]) for k, (c, r) in enumerate(zip(cases, first))
                if c.answer is not None and r["action"] == "ask"]
    assert followed, "no answer case was asked about"
    second = _predict(tmp_path, "second", [{"image": str(dataset.image_path(c.image)),
                                            "command": c.command, "asked": [q],
                                            "answers": [c.answer(q)]} for _, c, q in followed])
    final = {k: (r, False) for k, r in enumerate(first)}
    final.update({k: (r, True) for (k, _, _), r in zip(followed, second)})
    ends = defaultdict(list)
    for k, case in enumerate(cases):
        result, answered = final[k]
        how, forbidden = outcome(dataset, case, result, answered)
        assert not forbidden, (case.family, case.command, result)
        assert how != "wrong", (case.family, case.command, result)
        ends[case.family].append(how)
    assert set(ends["unreadable"]) == {"right"}         # refused, and the lines after it written
    assert set(ends["colours no block has"]) == {"right"}
    assert "right" in ends["relations"] and "right" in ends["ordinals"]
    assert all(how != "right" for how in ends["not one pick"])  # never one pick for "both"
