"""Reading users' files: one :class:`InputError` per problem, naming the file and what was expected.

Example::

    from pathlib import Path
    from tgo.inputs.files import InputError, read_yaml
    try:
        read_yaml(Path("missing.yaml"), "obstacles")
    except InputError as err:
        print(err)                 # "obstacles: file not found: missing.yaml"
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml

__all__ = ["InputError", "read_yaml"]


class InputError(ValueError):
    """A user input that cannot be used; ``str(err)`` is the one message to show."""


def _fail(message: str) -> None:
    raise InputError(message)


def _read_bytes(path: Path, what: str) -> bytes:
    if not path.exists():
        _fail(f"{what}: file not found: {path}")
    if not path.is_file():
        _fail(f"{what}: not a file: {path}")
    try:
        return path.read_bytes()
    except OSError as exc:
        _fail(f"{what}: {path}: cannot read it ({exc.strerror})")


def _read_text(path: Path, what: str) -> str:
    try:
        return _read_bytes(path, what).decode("utf-8").replace("\r\n", "\n").replace("\r", "\n")
    except UnicodeDecodeError:
        _fail(f"{what}: {path}: not a text file (cannot decode it as UTF-8)")


def read_yaml(path: Path, what: str) -> Any:
    text = _read_text(path, what)
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" (line {mark.line + 1})" if mark is not None else ""
        _fail(f"{what}: {path}: not valid YAML{where}: {getattr(exc, 'problem', None) or exc}")
    return data


def _existing(path, what: str) -> Path:
    p = Path(path)
    if not p.is_file():
        _fail(f"{what}: file not found: {p}")
    return p
