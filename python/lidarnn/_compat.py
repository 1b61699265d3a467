"""Names that were renamed: still accepted for one release, with a DeprecationWarning that names
the new one (docs/config.md lists them)."""

from __future__ import annotations

import warnings

#: the release after which the old names go
REMOVED_IN = "0.3"


def warn_renamed(old: str, new: str, where: str, stacklevel: int = 3) -> None:
    warnings.warn(
        f"{where}: {old!r} is deprecated, use {new!r} (the old name goes in {REMOVED_IN})",
        DeprecationWarning,
        stacklevel=stacklevel,
    )


def renamed_kwargs(
    kwargs: dict, aliases: dict[str, str], where: str, given: frozenset = frozenset()
) -> dict:
    """``kwargs`` with each deprecated key of ``aliases`` (old -> new) moved to its new name, one
    warning each; an option given under both names (``given``: the new names passed) is an
    error, as is any other unknown key."""
    out = {}
    for key, value in kwargs.items():
        new = aliases.get(key)
        if new is None:
            raise TypeError(f"{where}: unexpected keyword argument {key!r}")
        if new in kwargs or new in given:
            raise TypeError(f"{where}: {key!r} and {new!r} are the same option; give {new!r} only")
        warn_renamed(key, new, where, stacklevel=4)
        out[new] = value
    return out
