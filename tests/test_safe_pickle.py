"""The reader of untrusted pickles: plain data in every protocol, nothing else, within caps."""
import os
import pickle

import pytest

from it2p_lite.infra import safe_pickle

from helpers import RunsCommand

PLAIN = {"a": [1, 2.5, "x", None, True, False, (1, 2), (), (3,), (4, 5, 6, 7)],
         "b": {"c": [[]]}, "big": 2 ** 80, "neg": -5, "s": "é" * 300}


@pytest.mark.parametrize("protocol", range(6))
def test_plain_data_reads_back_in_every_protocol(protocol):
    assert safe_pickle.load(pickle.dumps(PLAIN, protocol=protocol)) == PLAIN
    assert safe_pickle.load(pickle.dumps([b"yy"], protocol=max(protocol, 3))) == [b"yy"]


def test_a_global_runs_nothing(tmp_path):
    marker = tmp_path / "ran"
    with pytest.raises(safe_pickle.PickleRefused, match=f"forbidden global {os.name}.system"):
        safe_pickle.load(pickle.dumps(RunsCommand(marker), protocol=2))
    assert not marker.exists()


def test_a_cycle_and_a_shared_tree_are_refused_by_the_caps():
    cycle = []
    cycle.append(cycle)
    with pytest.raises(safe_pickle.PickleRefused, match="nests deeper than 16 levels"):
        safe_pickle.load(pickle.dumps(cycle))
    leaf = ["x"] * 100
    shared = [[leaf] * 100] * 20  # 200,000 nodes from a few hundred bytes
    assert len(pickle.dumps(shared)) < 1000
    with pytest.raises(safe_pickle.PickleRefused, match="holds more than 100000 objects"):
        safe_pickle.load(pickle.dumps(shared))
    assert safe_pickle.load(pickle.dumps(shared), max_objects=300_000) == shared


def test_truncated_and_unread_opcodes_are_refused():
    data = pickle.dumps(PLAIN, protocol=4)
    with pytest.raises(safe_pickle.PickleRefused, match="malformed pickle"):
        safe_pickle.load(data[: len(data) // 2])
    with pytest.raises(safe_pickle.PickleRefused, match="opcode EMPTY_SET is not read"):
        safe_pickle.load(pickle.dumps({1, 2}, protocol=4))
