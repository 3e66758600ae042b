"""The accuracy figures' home is `body.accuracy` (the 2-D and 3-D evaluators share it); kept importable here."""

from body.accuracy import (
    BIN_DEG,
    BINS,
    CONFIDENT,
    GROSS_DEG,
    VISIBLE_SHARE,
    AccuracyTracker,
    ErrorStats,
    MemberTally,
    describe,
)

__all__ = ["BINS", "BIN_DEG", "CONFIDENT", "GROSS_DEG", "VISIBLE_SHARE", "AccuracyTracker", "ErrorStats",
           "MemberTally", "describe"]
