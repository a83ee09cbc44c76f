"""The one registry type: :class:`Registry`, a name -> object table with one lookup rule and one error.

:meth:`Registry.get` raises an error listing the known names (and the closest one),
:meth:`Registry.register` adds an entry (also as a decorator), :meth:`Registry.names` lists them. Every
named collection of the package is one: model names and weights files
(:data:`monsterpp.weights.catalogue.MODELS`, :data:`monsterpp.weights.catalogue.WEIGHTS`), model variants
(:data:`monsterpp.models.factory.VARIANTS`), evaluation methods (:data:`monsterpp.methods.STEREO_METHODS`,
:data:`monsterpp.methods.MVS_METHODS`), runtimes, monocular priors, benchmarks, datasets, training recipes
and evaluation suites.
"""

from __future__ import annotations

import difflib
from collections.abc import MutableMapping
from typing import Any, Callable, Dict, Generic, Iterator, List, Optional, Tuple, Type, TypeVar

from .errors import MonsterError, UnknownNameError

T = TypeVar("T")
_MISSING: Any = object()


class Registry(MutableMapping, Generic[T]):
    """Named objects of one ``kind`` (``"model"``, ``"recipe"``, ...).

    ``normalize`` maps a name as typed to its key (e.g. ``str.lower``), so lookups forgive case or
    suffixes; ``aliases`` of an entry resolve to it. A missing name raises ``error`` (a
    :class:`~monsterpp.core.errors.MonsterError` subclass, :class:`~monsterpp.core.errors.UnknownNameError` by
    default) with the message ``unknown KIND 'NAME'; known: A, B, ... (did you mean 'X'?)``.

    It is also a mutable mapping of the normalised keys (``in``, ``[]``, iteration, ``len``), so tests
    can add a stand-in entry with ``monkeypatch.setitem``.
    """

    def __init__(self, kind: str, *, normalize: Optional[Callable[[str], str]] = None,
                 error: Type[MonsterError] = UnknownNameError) -> None:
        self.kind = kind
        self._normalize = normalize or (lambda name: name)
        self._error = error
        self._entries: Dict[str, T] = {}
        self._aliases: Dict[str, str] = {}

    # ------------------------------------------------------------------------------- adding
    def register(self, name: str, obj: Any = _MISSING, *, aliases: Tuple[str, ...] = (), replace: bool = False) -> Any:
        """Add ``obj`` as ``name`` (and its ``aliases``); returns ``obj``. Without ``obj``, a decorator.

        Registering a taken name raises ``ValueError`` unless ``replace`` is true."""
        if obj is _MISSING:
            return lambda o: self.register(name, o, aliases=aliases, replace=replace)
        key = self._normalize(name)
        if key in self._entries and not replace:
            raise ValueError(f"{self.kind} {name!r} is registered already")
        self._entries[key] = obj
        for alias in aliases:
            self._aliases[self._normalize(alias)] = key
        return obj

    def unregister(self, name: str) -> Optional[T]:
        """Remove ``name`` (and aliases pointing at it); returns the entry, or ``None`` if there was none."""
        key = self._resolve(name)
        if key is None:
            return None
        self._aliases = {a: k for a, k in self._aliases.items() if k != key}
        return self._entries.pop(key)

    # ------------------------------------------------------------------------------ looking up
    def _resolve(self, name: Any) -> Optional[str]:
        if not isinstance(name, str):
            return None
        key = self._normalize(name)
        if key in self._entries:
            return key
        return self._aliases.get(key)

    def key(self, name: str) -> str:
        """The registered key that ``name`` (or an alias) stands for; the registry's error if none."""
        key = self._resolve(name)
        if key is None:
            raise self.unknown(name)
        return key

    def find(self, name: str) -> Optional[T]:
        """The entry called ``name`` (or one of its aliases), or ``None``."""
        key = self._resolve(name)
        return None if key is None else self._entries[key]

    def get(self, name: str, default: Any = _MISSING) -> T:  # type: ignore[override]
        """The entry called ``name``; an unknown name raises the registry's error listing the known ones
        (or returns ``default`` when one is given)."""
        key = self._resolve(name)
        if key is not None:
            return self._entries[key]
        if default is not _MISSING:
            return default
        raise self.unknown(name)

    def unknown(self, name: Any, extra: str = "") -> MonsterError:
        """The error for an unknown ``name`` (``extra`` is appended to the list of known names)."""
        names = self.names()
        close = difflib.get_close_matches(str(name), names, n=1) if isinstance(name, str) else []
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        return self._error(f"unknown {self.kind} {name!r}; known: {', '.join(names)}{extra}{hint}")

    def names(self) -> List[str]:
        """The registered keys, sorted."""
        return sorted(self._entries)

    # --------------------------------------------------------------------------- mapping protocol
    def __getitem__(self, name: str) -> T:
        return self.get(name)

    def __setitem__(self, name: str, obj: T) -> None:
        self.register(name, obj, replace=True)

    def __delitem__(self, name: str) -> None:
        if self.unregister(name) is None:
            raise KeyError(name)

    def __contains__(self, name: object) -> bool:
        return self._resolve(name) is not None  # type: ignore[arg-type]

    def __iter__(self) -> Iterator[str]:
        return iter(self._entries)

    def __len__(self) -> int:
        return len(self._entries)

    def __repr__(self) -> str:
        return f"Registry({self.kind!r}, {len(self)} entries)"
