"""How the commands show what they name: a path as the user typed it, a command line to paste
(pure: shared by the commands, the experiment launcher and the run inputs)."""

from __future__ import annotations


def shown_path(path: object) -> str:
    """A path as the commands print it: relative to the working directory when it lies inside it
    (as the user typed it, and the same for bags and plots), else absolute."""
    import os

    text = str(path)
    if not os.path.isabs(text):
        return text
    here = os.getcwd()
    full = os.path.normpath(text)  # symlinks kept: the path as reached, not as stored
    return os.path.relpath(full, here) if full.startswith(here.rstrip(os.sep) + os.sep) else text


def shell_quote(*words: object) -> str:
    """A command line a user can paste: each word shell-quoted where it needs it."""
    import shlex

    return " ".join(shlex.quote(str(w)) for w in words)
