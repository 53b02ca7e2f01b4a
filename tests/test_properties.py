"""Property-based tests (hypothesis): the tokenizer and ``predict`` on random text."""
import json

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from it2p_lite import data as D
from it2p_lite.language import tokenize

WORDS = st.sampled_from(["pick", "up", "the", "left", "upper", "right", "red", "blue", "block",
                         "which", "color", "is", "middle", "Ünïcode", "42", "x" * 60, "!", ""])
TEXT = st.one_of(st.text(max_size=200), st.lists(WORDS, max_size=30).map(" ".join))


@given(TEXT)
def test_tokens_are_lower_case_words_and_tokenizing_is_idempotent(text):
    tokens = tokenize(text)
    assert all(t and t == t.lower() and t.isalpha() for t in tokens)
    assert tokenize(" ".join(tokens)) == tokens
    assert tokenize(text.upper()) == tokenize(text.upper().lower())


@pytest.fixture(scope="module")
def predictor():
    from it2p_lite.app.predict import Predictor
    return Predictor(samples=2)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(TEXT)
def test_predict_gives_a_pixel_and_a_ranking_or_a_clear_error(predictor, dataset, text):
    image = dataset.image(15)
    try:
        out = predictor.predict(image, text)
    except ValueError as e:  # e.g. no word of the command is known
        assert str(e) and "\n" not in str(e)
        return
    assert 0 <= out["x"] < image.shape[1] and 0 <= out["y"] < image.shape[0]
    assert sorted(out["questions"]) == sorted(D.QUESTIONS)
    json.dumps(out)  # what the CLI writes


@settings(max_examples=10, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.lists(TEXT, min_size=1, max_size=4))
def test_predict_cli_streams_one_line_per_case_or_names_the_bad_one(dataset, tmp_path_factory, capsys, texts):
    from it2p_lite.app.cli import main
    tmp = tmp_path_factory.mktemp("cases")
    image = str(dataset.root / "train_img" / "0015.jpg")
    cases, out = tmp / "in.jsonl", tmp / "out.jsonl"
    cases.write_text("".join(json.dumps({"image": image, "command": t}) + "\n" for t in texts),
                     encoding="utf-8")
    capsys.readouterr()
    rc = main(["predict", "--cases", str(cases), "--out", str(out), "--samples", "2"])
    err = capsys.readouterr().err
    if rc == 2:  # a one-line error naming the line; the lines before it are in OUT.partial
        assert err.startswith(f"error: {cases}:") and err.count("\n") == 1, err
        line = int(err.split(":")[2])
        partial = tmp / "out.jsonl.partial"
        assert not out.exists()
        assert (len(partial.read_text().splitlines()) if partial.exists() else 0) == line - 1
        assert partial.exists() == (line > 1)
        return
    assert rc == 0 and not err
    rows = [json.loads(x) for x in out.read_text().splitlines()]
    assert len(rows) == len(texts) and all(np.isfinite([r["x"], r["y"]]).all() for r in rows)
