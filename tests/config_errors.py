"""How a bad Hydra override fails: the exception Hydra raises and the schema error behind it."""

from __future__ import annotations

import re

import pytest
from hydra.errors import ConfigCompositionException


def assert_composition_fails(compose, override: str, error: type, message: str, cause: type | None,
                             cause_message: str | None) -> None:
    """``compose([override])`` raises exactly ``error`` (a ConfigCompositionException: Hydra wraps
    every bad override) matching ``message``; its cause is exactly ``cause`` (the typed schema's
    own error: a bad value or type, an unknown key), matching ``cause_message``, or None."""
    with pytest.raises(ConfigCompositionException, match=message) as info:
        compose([override])
    assert type(info.value) is error, type(info.value)
    if cause is None:
        assert info.value.__cause__ is None, repr(info.value.__cause__)
    else:
        assert type(info.value.__cause__) is cause, type(info.value.__cause__)
        assert re.search(cause_message, str(info.value.__cause__)), str(info.value.__cause__)
