"""The package's exception base.

Every error the project raises on purpose derives from :class:`UcfasError` (and, where it
says what kind of mistake it is, from the matching built-in too: a bad value is also a
``ValueError``). Library code raises; only the command-line layer (``ucfas_mav.cli`` and
``ucfas_mav/commands``) maps errors to messages and exit codes.
"""

from __future__ import annotations


class UcfasError(Exception):
    """Base of every error ucfas-mav and its bundled vehicle raise on purpose."""
