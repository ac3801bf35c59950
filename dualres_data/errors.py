"""The one exception family of dualres.

Every error a user can cause is a :class:`DualresError` whose message names the file, the topic and
the time or step, and says how to fix it. Command-line entry points catch it and print one line.
"""

from __future__ import annotations

# Exit codes shared by every dualres command (documented in docs/cli.md).
EXIT_OK = 0  # every input passed / the job finished
EXIT_PROBLEMS = 1  # the inputs were read, but some have problems (validation failures, bad labels)
EXIT_UNREADABLE = 2  # an input could not be read at all, or the arguments are wrong


class DualresError(Exception):
    """A problem with the user's input or arguments; the message is meant for a person."""

    exit_code = EXIT_PROBLEMS


class LogReadError(DualresError):
    """A log cannot be read at all (not MCAP, empty, truncated beyond recovery)."""

    exit_code = EXIT_UNREADABLE


class DamagedLogError(LogReadError):
    """A log that was written whole once but is damaged now: cut off (no summary section) or a
    chunk that fails its CRC. The log was read, so this is a problem (exit 1), as validate says."""

    exit_code = EXIT_PROBLEMS


class ContractError(DualresError):
    """A log is readable but does not follow the log contract (missing topic, wrong schema...)."""


class UsageError(DualresError):
    """Bad command-line arguments or configuration."""

    exit_code = EXIT_UNREADABLE
