"""Parameters declared from a settings dataclass, so each default is written once, in the
library's dataclass, and the node only adds descriptions."""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping

from rcl_interfaces.msg import ParameterDescriptor
from rclpy.node import Node

_NONE = object()


def declare(node: Node, name: str, default, description: str):
    """One parameter with its description; its value (the default unless overridden)."""
    return node.declare_parameter(name, default, ParameterDescriptor(
        description=description)).value


def declare_settings(node: Node, defaults, descriptions: Mapping[str, str | tuple[str, object]],
                     prefix: str = ""):
    """``defaults`` (a dataclass) with every described field read from the parameter
    ``prefix + field``, declared with the field's value as its default.

    A description may be ``(text, stand_in)`` for a field whose default is None: the parameter
    is declared with ``stand_in`` (e.g. 0, since a parameter needs a type) and reads back as
    None while it holds it. Sequences become tuples, as frozen settings hold them."""
    values = {}
    for field, text in descriptions.items():
        stand_in = _NONE
        if isinstance(text, tuple):
            text, stand_in = text
        value = getattr(defaults, field)
        if value is None:
            if stand_in is _NONE:
                raise TypeError(f"{type(defaults).__name__}.{field} defaults to None: give "
                                "a stand-in value beside its description")
            value = stand_in
        sequence = isinstance(value, (tuple, list))
        read = declare(node, prefix + field, list(value) if sequence else value, text)
        if stand_in is not _NONE and read == stand_in:
            read = None
        elif sequence:
            read = tuple(read)
        values[field] = read
    return dataclasses.replace(defaults, **values)
