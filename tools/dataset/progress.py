"""A progress bar for long steps: tqdm on stderr when stderr is a terminal, silent otherwise."""

from __future__ import annotations

import sys
from collections.abc import Iterable, Iterator
from typing import TypeVar

T = TypeVar("T")


def progress(items: Iterable[T], desc: str, total: int | None = None) -> Iterator[T]:
    """Yield `items`, drawing a bar on stderr only when it is a TTY (CI logs stay clean)."""
    if not sys.stderr.isatty():
        yield from items
        return
    try:
        from tqdm import tqdm
    except ImportError:
        yield from _simple_bar(items, desc, total)
        return
    yield from tqdm(items, desc=desc, total=total, file=sys.stderr, leave=False, dynamic_ncols=True)


def _simple_bar(items: Iterable[T], desc: str, total: int | None) -> Iterator[T]:
    """A dependency-free bar: `desc: i/total` rewritten in place."""
    for i, item in enumerate(items, 1):
        sys.stderr.write(f"\r{desc}: {i}/{total if total is not None else '?'}")
        sys.stderr.flush()
        yield item
    sys.stderr.write("\n")
