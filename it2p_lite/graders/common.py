"""Shared by the lesson graders: the pass line every check prints, the numeric-array
coercion that the lesson 00 and 07 graders use, the pick of the first hint that fits, and
the guard that refuses a student function calling the package's own answer.
"""
from __future__ import annotations

import functools
import sys
import threading

import numpy as np


def passed(what: str) -> None:
    print(f"passed: {what}")


def _as_float_array(a, what):
    try:
        return np.asarray(a, dtype=np.float64)
    except (TypeError, ValueError):
        raise AssertionError(f"{what} should be a numeric array, got {type(a).__name__}") from None


def first_hint(*cases: tuple[bool, str]) -> str:
    """The hint of the first (condition, hint) pair whose condition holds, else ""."""
    return next((hint for holds, hint in cases if holds), "")


def refuse_shortcuts(fn, *references):
    """``fn`` wrapped so that a call of one of ``references`` (the package's own answer to
    the exercise) from inside it, however it is reached (directly, a lambda, an alias under
    another name, a helper), fails the check with a message saying so."""
    names = {r.__code__: (f"the package's {r.__module__.removeprefix('it2p_lite.')}.{r.__qualname__}"
                          if r.__module__.startswith("it2p_lite") else f"{r.__module__}.{r.__qualname__}")
             for r in (getattr(r, "__func__", r) for r in references)}
    if getattr(fn, "__func__", fn) in {getattr(r, "__func__", r) for r in references}:
        raise AssertionError(f"this is {names[getattr(fn, '__func__', fn).__code__]} "
                             "itself: the exercise is to write it yourself")

    def shortcut(hits):
        if hits[0] is _UNWATCHED:
            return AssertionError("your function changes the grader's watch on its calls "
                                  "(sys.setprofile or sys.settrace): the check cannot trust it")
        return AssertionError(f"your function calls {hits[0]}, the answer itself: "
                              "the exercise is to write it yourself")

    @functools.wraps(fn)
    def guarded(*args, **kwargs):
        hits, running = [], [True]

        def watch(frame, event, arg):
            if event == "call" and frame.f_code in names:
                hits.append(names[frame.f_code])
            elif event == "c_call" and running[0] and arg in _HOOKS:  # switched off or replaced
                hits.insert(0, _UNWATCHED)

        previous = sys.getprofile()
        sys.setprofile(watch)
        try:
            out = fn(*args, **kwargs)
        except Exception:
            if hits:
                raise shortcut(hits) from None
            raise
        finally:
            running[0] = False
            still_watched = sys.getprofile() is watch
            sys.setprofile(previous)
        if not still_watched:
            hits.insert(0, _UNWATCHED)
        if hits:
            raise shortcut(hits)
        return out
    return guarded


_UNWATCHED = object()  #: the hit of a call that changes the profile or trace hook
_HOOKS = (sys.setprofile, sys.settrace, threading.setprofile, threading.settrace,
          *(getattr(threading, n) for n in ("setprofile_all_threads", "settrace_all_threads")
            if hasattr(threading, n)))
