"""Group lookup that stays flat as models grow: a name index over the group keys, and lazy preparation.

:class:`GroupNameIndex` resolves (kitchen, human, table, context) names with dictionary lookups of their
case-folded spellings, level by level, instead of scanning every group; a request that names all four
levels is one lookup. :class:`LazyPrepared` prepares a group's query tables the first time it is asked
for, so a model of thousands of groups (itself decoded lazily, :class:`~costmap_learning.model.persistence.
LazyGroups`) is ready to answer at once and a query pays only for its own group.
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from typing import Generic, TypeVar

from costmap_learning.demonstrations.records import GroupKey

__all__ = ["GroupNameIndex", "LazyPrepared", "NameNode"]

S = TypeVar("S")
P = TypeVar("P")


@dataclass(frozen=True)
class NameNode:
    """The names one level below a chosen prefix of names.

    Attributes
    ----------
    members : tuple of str
        The distinct names at this level, sorted.
    folded : Mapping of str to str
        Case-folded name to the first member (in sorted order) with that case-folded spelling.
    children : Mapping of str to NameNode
        The next level below each member; empty at the last level.
    """

    members: tuple[str, ...]
    folded: Mapping[str, str]
    children: Mapping[str, NameNode]


def _node(keys: Sequence[GroupKey], level: int) -> NameNode:
    by_member: dict[str, list[GroupKey]] = {}
    for key in keys:
        by_member.setdefault(key[level], []).append(key)
    members = tuple(sorted(by_member))
    folded: dict[str, str] = {}
    for m in members:
        folded.setdefault(m.casefold(), m)
    children = {m: _node(by_member[m], level + 1) for m in members} if level < 3 else {}
    return NameNode(members, folded, children)


def _collides(node: NameNode) -> bool:
    """Whether two names of one level differ only in case, anywhere in the tree."""
    return len(node.folded) < len(node.members) or any(_collides(child) for child in node.children.values())


class GroupNameIndex:
    """The group keys as a tree of names, for resolving a request's names without scanning the groups.

    Parameters
    ----------
    keys : iterable of GroupKey
        The model's groups.

    Notes
    -----
    Looking names up level by level, each case-insensitively, gives what a scan of the groups gives: at
    every level, the first sorted member whose case-folded spelling matches. A request naming all four
    levels is answered by one lookup of the case-folded tuple, unless two names of one level differ only
    in case (then the level-by-level walk decides, as it always may).
    """

    def __init__(self, keys: Iterable[GroupKey]) -> None:
        ordered = sorted(set(keys))
        self.root: NameNode = _node(ordered, 0)
        self._exact: dict[tuple[str, ...], GroupKey] | None = None
        if not _collides(self.root):
            self._exact = {tuple(name.casefold() for name in key): key for key in ordered}

    def exact(self, names: Sequence[str]) -> GroupKey | None:
        """The group all four ``names`` mean (case-insensitively) when the one-lookup path applies, else None."""
        if self._exact is None:
            return None
        return self._exact.get(tuple(name.casefold() for name in names))

    def node(self, prefix: Sequence[str]) -> NameNode:
        """The level below the chosen members ``prefix`` (each an exact member name)."""
        node = self.root
        for name in prefix:
            node = node.children[name]
        return node


class LazyPrepared(Mapping[GroupKey, P], Generic[S, P]):
    """``prepare(source[key])``, computed on first lookup and kept; keys and order are the source's.

    Safe to share between threads: two threads asking for the same new key may both prepare it, and one
    result is kept (so ids of what it holds stay stable after the first lookup returns).
    """

    def __init__(self, source: Mapping[GroupKey, S], prepare: Callable[[S], P]) -> None:
        self._source = source
        self._prepare = prepare
        self._done: dict[GroupKey, P] = {}
        self._lock = threading.Lock()

    def __getitem__(self, key: GroupKey) -> P:
        hit = self._done.get(key)
        if hit is not None:
            return hit
        prepared = self._prepare(self._source[key])
        with self._lock:
            return self._done.setdefault(key, prepared)

    def __iter__(self) -> Iterator[GroupKey]:
        return iter(self._source)

    def __len__(self) -> int:
        return len(self._source)

    def __contains__(self, key: object) -> bool:
        return key in self._source
