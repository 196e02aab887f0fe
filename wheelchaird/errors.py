"""The daemon's error types: a bad configuration file names the file and the field."""

from __future__ import annotations


class ConfigError(ValueError):
    """A configuration, map or rule-base file is missing, unreadable or invalid.

    The message always names the file and, where there is one, the field
    (for a rule base: the rule or the term) and what is wrong with it.
    """
