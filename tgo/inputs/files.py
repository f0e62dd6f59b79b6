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


def input_error(message: str) -> None:
    raise InputError(message)


def read_bytes_file(path: Path, what: str) -> bytes:
    if not path.exists():
        input_error(f"{what}: file not found: {path}")
    if not path.is_file():
        input_error(f"{what}: not a file: {path}")
    try:
        return path.read_bytes()
    except OSError as exc:
        input_error(f"{what}: {path}: cannot read it ({exc.strerror})")


def read_text_file(path: Path, what: str) -> str:
    try:
        return read_bytes_file(path, what).decode("utf-8").replace("\r\n", "\n").replace("\r", "\n")
    except UnicodeDecodeError:
        input_error(f"{what}: {path}: not a text file (cannot decode it as UTF-8)")


def read_yaml(path: Path, what: str) -> Any:
    text = read_text_file(path, what)
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" (line {mark.line + 1})" if mark is not None else ""
        input_error(f"{what}: {path}: not valid YAML{where}: {getattr(exc, 'problem', None) or exc}")
    return data


def existing_file(path, what: str) -> Path:
    p = Path(path)
    if not p.is_file():
        input_error(f"{what}: file not found: {p}")
    return p
