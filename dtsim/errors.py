"""Errors that the command-line front ends turn into one line and exit code 2."""


class UsageError(Exception):
    """Bad user input (unknown system or preset, bad value, unusable path): reported in one line, exit code 2."""


class ValidationError(Exception):
    """A shard or dataset that breaks the schema, its invariants or its checksums."""
