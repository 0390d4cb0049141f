"""Errors of the ingest; all are ``ValueError``s whose message names the file and what to do."""

from __future__ import annotations


class IngestError(ValueError):
    """Base class of ingest errors."""


class MalformedFileError(IngestError):
    """A raw file that cannot be read as a whole: compression, encoding, no header, empty."""


class SchemaMismatchError(IngestError):
    """A raw file whose columns do not map onto a known schema of its portal."""


class StrictQuarantineError(IngestError):
    """``--strict`` was given and some rows were quarantined."""
