"""A reader for untrusted pickles (the dataset's question files hold pickles).

``load(data, callables)`` interprets the pickle itself, opcode by opcode, and builds only
plain data (None, bool, int, float, str, bytes, tuple, list, dict) and what the few
``callables`` the caller names return: it imports nothing and calls nothing else. It stops
at ``max_objects`` objects, counted as a tree (a shared or cyclic reference counts each
time it is reached), and at ``max_depth`` levels of nesting, so a small file cannot make
it, or whoever walks what it returns, hang, exhaust memory or overflow the stack.
"""
from __future__ import annotations

import pickletools
from typing import Callable

MAX_OBJECTS = 100_000  #: default cap on the objects of one pickle, counted as a tree
MAX_DEPTH = 16  #: default cap on its nesting

_PLAIN = (type(None), bool, int, float, str, bytes, tuple, list, dict)
_CONSTANTS = {"NONE": None, "NEWTRUE": True, "NEWFALSE": False, "EMPTY_TUPLE": ()}
_VALUES = {"INT", "BININT", "BININT1", "BININT2", "LONG", "LONG1", "LONG4", "FLOAT",
           "BINFLOAT", "STRING", "BINSTRING", "SHORT_BINSTRING", "UNICODE", "BINUNICODE",
           "SHORT_BINUNICODE", "BINUNICODE8", "BINBYTES", "SHORT_BINBYTES", "BINBYTES8"}
_TUPLES = {"TUPLE1": 1, "TUPLE2": 2, "TUPLE3": 3}


class PickleRefused(ValueError):
    """An untrusted pickle holds something the reader does not build; the message says what."""


def load(data: bytes, callables: dict[tuple[str, str], Callable] | None = None,
         max_objects: int = MAX_OBJECTS, max_depth: int = MAX_DEPTH):
    """The object pickled in ``data``; ``callables`` maps the globals it may name,
    ``(module, name)``, to what REDUCE calls in their place (BUILD calls the result's
    ``__setstate__``). Anything else raises :class:`PickleRefused`."""
    machine = _Machine(callables or {}, max_objects)
    try:
        obj = machine.run(data)
    except PickleRefused:
        raise
    except (ValueError, TypeError, IndexError, KeyError, AttributeError, UnicodeError,
            OverflowError, MemoryError, RecursionError) as e:
        raise PickleRefused(f"malformed pickle ({type(e).__name__}: {e})") from None
    check_size(obj, max_objects, max_depth, machine.parts, machine.allowed)
    return obj


class _Machine:
    """The pickle virtual machine, for the opcodes of plain data, memo, GLOBAL, REDUCE and
    BUILD; ``stack`` is the part above the last MARK, as in :mod:`pickle`."""

    def __init__(self, callables, max_objects):
        self.callables, self.max_objects = callables, max_objects
        self.allowed = {id(f) for f in callables.values()}
        self.stack, self.marks, self.memo = [], [], {}
        self.parts: dict[int, tuple] = {}  # id -> (a made object, what it was made from)
        self.count = 0

    def pop(self):
        if not self.stack:
            raise PickleRefused("malformed pickle (an opcode needs an item the stack lacks)")
        return self.stack.pop()

    def pop_mark(self) -> list:
        if not self.marks:
            raise PickleRefused("malformed pickle (a MARK is missing)")
        items, self.stack = self.stack, self.marks.pop()
        return items

    def top(self, kind, name):
        if not self.stack or not isinstance(self.stack[-1], kind):
            raise PickleRefused(f"malformed pickle ({name} needs a {kind.__name__})")
        return self.stack[-1]


    def run(self, data: bytes):
        for op, arg, _pos in pickletools.genops(data):
            name = op.name
            self.count += 1  # an object takes a few opcodes (push, memo, mark, append)
            if self.count > 4 * self.max_objects:
                raise PickleRefused(f"has more than {4 * self.max_objects} opcodes")
            if name == "STOP":
                if len(self.stack) != 1 or self.marks:
                    raise PickleRefused("malformed pickle (STOP with no single object)")
                return self.stack[0]
            self.step(name, arg)
        raise PickleRefused("malformed pickle (no STOP)")

    def step(self, name, arg):
        stack = self.stack
        if name in _VALUES:
            stack.append(arg)
        elif name in _CONSTANTS:
            stack.append(_CONSTANTS[name])
        elif name in ("PROTO", "FRAME"):
            if name == "PROTO" and arg > 5:
                raise PickleRefused(f"pickle protocol {arg} is unknown")
        elif name == "MARK":
            self.marks.append(stack)
            self.stack = []
        elif name == "POP":
            self.pop() if stack else self.pop_mark()
        elif name == "POP_MARK":
            self.pop_mark()
        elif name == "DUP":
            stack.append(self.top(object, name))
        elif name == "EMPTY_LIST":
            stack.append([])
        elif name == "EMPTY_DICT":
            stack.append({})
        elif name in ("TUPLE", "LIST"):
            items = self.pop_mark()
            self.stack.append(tuple(items) if name == "TUPLE" else items)
        elif name in _TUPLES:
            items = tuple(reversed([self.pop() for _ in range(_TUPLES[name])]))
            stack.append(items)
        elif name == "DICT":
            items = self.pop_mark()
            self.stack.append(dict(zip(items[::2], items[1::2])))
        elif name == "APPEND":
            value = self.pop()
            self.top(list, name).append(value)
        elif name == "APPENDS":
            items = self.pop_mark()
            self.top(list, name).extend(items)
        elif name == "SETITEM":
            value, key = self.pop(), self.pop()
            self.top(dict, name)[key] = value
        elif name == "SETITEMS":
            items = self.pop_mark()
            self.top(dict, name).update(zip(items[::2], items[1::2]))
        elif name in ("PUT", "BINPUT", "LONG_BINPUT", "MEMOIZE"):
            self.memo[len(self.memo) if name == "MEMOIZE" else arg] = self.top(object, name)
        elif name in ("GET", "BINGET", "LONG_BINGET"):
            if arg not in self.memo:
                raise PickleRefused(f"malformed pickle (memo entry {arg} is not set)")
            stack.append(self.memo[arg])
        elif name in ("GLOBAL", "STACK_GLOBAL"):
            if name == "GLOBAL":
                module, _, attr = arg.partition(" ")
            else:
                attr, module = self.pop(), self.pop()
            if (module, attr) not in self.callables:
                raise PickleRefused(f"forbidden global {module}.{attr}")
            stack.append(self.callables[(module, attr)])
        elif name == "REDUCE":
            args, f = self.pop(), self.pop()
            if id(f) not in self.allowed or not isinstance(args, tuple):
                raise PickleRefused("REDUCE of something that is not an allowed global")
            made = f(*args)
            self.parts[id(made)] = (made, args)
            stack.append(made)
        elif name == "BUILD":
            state = self.pop()
            inst = self.top(object, name)
            if id(inst) not in self.parts:
                raise PickleRefused(f"BUILD on a {type(inst).__name__}")
            inst.__setstate__(state)
            self.parts[id(inst)] += (state,)
        else:
            raise PickleRefused(f"opcode {name} is not read")


def check_size(obj, max_objects: int = MAX_OBJECTS, max_depth: int = MAX_DEPTH,
               parts: dict[int, tuple] | None = None, leaves: set[int] = frozenset()) -> None:
    """Raise :class:`PickleRefused` if ``obj``, walked as a tree (into the containers, and
    into what ``parts`` says each made object was made from), has more than ``max_objects``
    nodes or more than ``max_depth`` levels, or holds anything but plain data, made objects
    and the ``leaves`` (ids). Iterative: any depth and any sharing is safe."""
    parts = parts or {}
    todo, seen = [(obj, 1)], 0
    while todo:
        x, depth = todo.pop()
        seen += 1
        if seen > max_objects:
            raise PickleRefused(f"holds more than {max_objects} objects")
        if depth > max_depth:
            raise PickleRefused(f"nests deeper than {max_depth} levels")
        if isinstance(x, (list, tuple)):
            todo.extend((y, depth + 1) for y in x)
        elif isinstance(x, dict):
            todo.extend((y, depth + 1) for kv in x.items() for y in kv)
        elif id(x) in parts:
            todo.extend((y, depth + 1) for y in parts[id(x)][1:])
        elif not isinstance(x, _PLAIN) and id(x) not in leaves:
            raise PickleRefused(f"holds a {type(x).__name__}")
