"""``predict`` streams: a line in, a line out, so memory does not grow with the file."""
import json
import tracemalloc

from it2p_lite.app.bench import stream_memory
from it2p_lite.app.predict import predict_cases


class CountingPredictor:
    """Stands in for F_T: the same answer for every case, and how many it was asked."""
    calls = 0

    def predict(self, image, command):
        self.calls += 1
        return {"x": 1.0, "y": 2.0, "questions": ["red"]}


def test_a_100000_line_cases_file_is_predicted_in_flat_memory(tmp_path):
    src, out = tmp_path / "cases.jsonl", tmp_path / "out.jsonl"
    line = json.dumps({"image": "0015.jpg", "command": "pick up the left yellow block"}) + "\n"
    src.write_text(line * 100_000)
    predictor = CountingPredictor()
    tracemalloc.start()
    n = predict_cases(src, out, predictor=predictor)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert n == predictor.calls == 100_000
    assert sum(1 for _ in open(out)) == 100_000
    assert src.stat().st_size > 6_000_000 and peak < 200_000  # bytes: a few lines' worth


def test_bench_stream_reports_memory_along_the_file(dataset):
    r = stream_memory(40, samples=1)
    assert r["written"] == r["predicted"] == 40
    assert list(r["rss_mb"]) == ["1%", "10%", "50%", "100%"]
    assert all(mb > 50 for mb in r["rss_mb"].values()) and r["lines_per_s"] > 0
