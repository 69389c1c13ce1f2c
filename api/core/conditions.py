"""Conditional requests on stored documents (RFC 9110 section 13): the ETag is the version.

A stored document's version ``3`` is the strong entity tag ``"3"``. ``If-Match`` makes a PUT
or DELETE conditional on one of its tags (strong comparison; ``*``: on existence),
``If-None-Match`` on none of them matching (weak comparison; ``*``: on absence), and on GET
an ``If-None-Match`` that matches answers 304. The conditions are evaluated by the store
inside the write transaction (:meth:`api.core.store.Store.put`, ``precondition=``).
"""

from __future__ import annotations

import re
from collections.abc import Callable

from .errors import InvalidInput, PreconditionFailed

__all__ = [
    "Conditions",
    "etag",
    "not_modified",
    "parse_etags",
    "IF_MATCH_DOC",
    "IF_NONE_MATCH_PUT_DOC",
    "IF_NONE_MATCH_GET_DOC",
    "ETAG_HEADER",
]

# entity-tag = [ "W/" ] DQUOTE *etagc DQUOTE ; etagc = %x21 / %x23-7E / obs-text
_ENTITY_TAG = re.compile(r'[ \t]*(W/)?"([\x21\x23-\x7e\x80-\xff]*)"[ \t]*(?:,|$)')
_HEADER_NAMES = {"if-match": "If-Match", "if-none-match": "If-None-Match"}

IF_MATCH_DOC = (
    'Write only if the stored document\'s ETag is one of these (e.g. `"3"`, the version read '
    "before); `*`: only if the document exists. Otherwise 412 and nothing is written."
)
IF_NONE_MATCH_PUT_DOC = (
    "`*`: create only, 412 if the id exists; or entity tags the stored document must not "
    "match (412 if it does)."
)
IF_NONE_MATCH_GET_DOC = (
    "304 Not Modified (no body) if the stored document's ETag matches one of these (weak "
    "comparison), or `*` and it exists."
)
ETAG_HEADER = {
    "ETag": {
        "description": 'The document version as a strong entity tag, e.g. `"3"`; send it back '
        "in If-Match to write only that version",
        "required": True,
        "schema": {"type": "string"},
    }
}

Tags = str | list[tuple[bool, str]] | None


def etag(version: int) -> str:
    """The strong entity tag of a document version: ``3`` -> ``"3"``."""
    return f'"{int(version)}"'


def parse_etags(value: str | None, header: str) -> Tags:
    """An If-Match / If-None-Match value: ``None`` (absent), ``"*"``, or ``[(weak, opaque)]``.

    Raises
    ------
    InvalidInput
        A malformed value, 422 at ``["header", header]``.
    """
    if value is None:
        return None
    name = _HEADER_NAMES.get(header, header)
    text = value.strip(" \t")
    if text == "*":
        return "*"
    tags: list[tuple[bool, str]] = []
    pos = 0
    while pos < len(text):
        m = _ENTITY_TAG.match(text, pos)
        if m is None or m.end() == pos:
            example = f'"{text}"' if text.isdigit() else '"3"'
            raise InvalidInput(
                f"{name} must be * or a comma-separated list of quoted entity tags such as "
                f"{example}; got {value!r}",
                ("header", header),
            )
        tags.append((m.group(1) is not None, m.group(2)))
        pos = m.end()
    if not tags:
        raise InvalidInput(
            f'{name} is empty: give * or entity tags such as "3"', ("header", header)
        )
    return tags


def _tags_text(tags) -> str:
    return ", ".join(("W/" if weak else "") + f'"{opaque}"' for weak, opaque in tags)


def not_modified(if_none_match: str | None, version: int) -> bool:
    """GET: does ``If-None-Match`` match the stored version (weak comparison)?"""
    tags = parse_etags(if_none_match, "if-none-match")
    if tags is None:
        return False
    return tags == "*" or any(o == str(version) for _, o in tags)


class Conditions:
    """The preconditions of a PUT or DELETE, evaluated by the store inside its transaction.

    ``If-Match`` uses the strong comparison (a weak tag never matches), ``If-None-Match`` the
    weak one; a version is the opaque tag ``str(version)`` and an absent document is 0.
    Malformed headers raise :class:`InvalidInput` on construction.
    """

    def __init__(self, if_match: str | None, if_none_match: str | None = None):
        self.if_match = parse_etags(if_match, "if-match")
        self.if_none_match = parse_etags(if_none_match, "if-none-match")

    @property
    def precondition(self) -> Callable[[int], bool] | None:
        """``precondition(current_version) -> bool`` for the store, or None without headers."""
        if self.if_match is None and self.if_none_match is None:
            return None
        return lambda current: self._failed_header(current) is None

    def _failed_header(self, current: int) -> str | None:
        tag = str(current)
        if self.if_match is not None:
            if self.if_match == "*":
                ok = current > 0
            else:
                ok = current > 0 and any(not w and o == tag for w, o in self.if_match)
            if not ok:
                return "if-match"
        if self.if_none_match is not None:
            if self.if_none_match == "*":
                ok = current == 0
            else:
                ok = current == 0 or not any(o == tag for _, o in self.if_none_match)
            if not ok:
                return "if-none-match"
        return None

    def failure(self, what: str, doc_id: str, current: int) -> PreconditionFailed:
        """The 412 of a failed precondition against the stored version ``current``."""
        header = self._failed_header(current) or "if-match"
        if current == 0:
            state = f"no {what} with id {doc_id!r} exists"
        else:
            state = f"{what} {doc_id!r} is at version {current} (ETag {etag(current)})"
        if header == "if-match":
            if self.if_match == "*":
                msg = f"If-Match: * needs an existing {what}, but {state}"
            else:
                given = _tags_text(self.if_match)
                msg = f"If-Match: {given} expects that version, but {state}"
                if any(w and o == str(current) for w, o in self.if_match):
                    msg += " (If-Match compares strongly: a weak W/ tag never matches)"
        elif self.if_none_match == "*":
            msg = f"If-None-Match: * writes only a new {what}, but {state}"
        else:
            given = _tags_text(self.if_none_match)
            msg = f"If-None-Match: {given} excludes the stored version, but {state}"
        headers = {"ETag": etag(current)} if current > 0 else None
        return PreconditionFailed(
            "precondition failed: " + msg, ("header", header), headers=headers
        )
