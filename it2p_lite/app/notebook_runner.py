"""What runs inside a submission's sandbox: execute one notebook top to bottom in a fresh
kernel, and write it back, outputs and errors included, after every cell (so a notebook
stopped at its time limit still shows how far it got).

``python -m it2p_lite.app.notebook_runner IN OUT CELL_SECONDS``. A cell that raises does not
stop the run (the graders' cells are meant to fail on a stub); a cell that runs past its time,
or a kernel that dies, ends it, and the notebook's metadata says why
(``metadata.it2p_grading.stopped``).
"""
from __future__ import annotations

import os
import sys


def _write(nb, out: str) -> None:
    import nbformat
    tmp = f"{out}.tmp"
    with open(tmp, "w", encoding="utf-8") as f:
        nbformat.write(nb, f)
    os.replace(tmp, out)


def execute(source: str, out: str, cell_s: float) -> None:
    import nbformat
    from nbclient import NotebookClient
    from nbclient.exceptions import CellTimeoutError, DeadKernelError
    nb = nbformat.read(source, as_version=4)
    nb.metadata["it2p_grading"] = {"stopped": ""}

    def executed(cell, cell_index, execute_reply):
        status = (execute_reply or {}).get("content", {}).get("status", "")
        cell.metadata["it2p_grading"] = {"status": status}
        _write(nb, out)

    client = NotebookClient(nb, timeout=cell_s, allow_errors=True, kernel_name="python3",
                            resources={"metadata": {"path": os.getcwd()}},
                            on_cell_executed=executed, iopub_timeout=10)
    _write(nb, out)
    try:
        client.execute()
    except CellTimeoutError:
        nb.metadata["it2p_grading"]["stopped"] = f"a cell ran past its {cell_s:g} s"
    except DeadKernelError:
        nb.metadata["it2p_grading"]["stopped"] = "the kernel died (exited or crashed)"
    except Exception as e:  # the kernel could not start, or nbclient failed: said in the notebook
        nb.metadata["it2p_grading"]["stopped"] = f"the run failed: {type(e).__name__}: {e}"[:500]
    _write(nb, out)


if __name__ == "__main__":
    execute(sys.argv[1], sys.argv[2], float(sys.argv[3]))
