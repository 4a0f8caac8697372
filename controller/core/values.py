"""The base of the core's native value classes.

A value built every tick is a class with ``Final`` attributes and ``__slots__``
rather than a ``NamedTuple``: compiled, a ``NamedTuple`` is still built by its
Python-generated ``__new__`` (about 2.8 k instructions), a native class by a
compiled ``__init__`` (about 0.1 k; docs/architecture.md, "Compiled core").
Immutable to mypy (``Final``) and, compiled, at run time (``AttributeError``).

:class:`Value` gives each one the same ``__repr__``, ``__eq__`` and ``__hash__``
from the one list of its fields, ``_fields``, in declaration order (which is
also its ``__slots__``)::

    class Walker(Value):
        _fields = ("x_m", "y_m", "vx_mps", "vy_mps")
        __slots__ = _fields
        x_m: Final[float]
        ...

The ``repr`` is a ``NamedTuple``'s, ``Walker(x_m=0.0, y_m=1.0, ...)``, and so
are ``_replace`` and pickling (by class and fields); equal
means the same class and equal fields, compared as a tuple of them is (a NaN
field is equal only to the same float object, and a compiled class boxes its
float fields anew on each read, so compare values with NaN fields by ``repr``).
"""

from __future__ import annotations

from typing import Any, ClassVar, TypeVar, cast

__all__ = ["Value"]

_V = TypeVar("_V", bound="Value")


class Value:
    """Base of a native value class: ``repr``, equality and hash from ``_fields``."""

    __slots__ = ()
    _fields: ClassVar[tuple[str, ...]] = ()
    """The fields in declaration order (a subclass lists its own)."""

    def _values(self) -> tuple[object, ...]:
        return tuple([getattr(self, name) for name in self._fields])

    def __repr__(self) -> str:
        shown = ", ".join([f"{name}={getattr(self, name)!r}" for name in self._fields])
        return f"{type(self).__name__}({shown})"

    def __eq__(self, other: object) -> bool:
        if type(other) is not type(self) or not isinstance(other, Value):
            return NotImplemented
        return self._values() == other._values()

    def __ne__(self, other: object) -> bool:
        if type(other) is not type(self) or not isinstance(other, Value):
            return NotImplemented
        return self._values() != other._values()

    def __hash__(self) -> int:
        return hash(self._values())

    def __reduce__(self) -> tuple[object, tuple[object, ...]]:
        """Pickled and copied as its class and fields (a compiled class has no
        ``__dict__`` for the default protocol to restore)."""
        return (type(self), self._values())

    def _replace(self: _V, **changes: object) -> _V:
        """A copy with ``changes`` to some fields, as a ``NamedTuple``'s ``_replace``."""
        values = dict(zip(self._fields, self._values(), strict=True))
        values.update(changes)
        return cast(Any, type(self))(**values)  # type: ignore[no-any-return]
