"""What can go wrong while designing, each as a one-line message with a fix hint."""

from __future__ import annotations


class DesignError(Exception):
    """A design could not run (bad input, a backend that cannot answer): exit status 2."""


class BackendError(DesignError):
    """The model could not be asked: unreachable server, HTTP error, bad reply envelope."""


class AnswerTooLarge(DesignError):
    """An answer went over the size cap; it is refused unread rather than parsed."""

    def __init__(self, size: int, cap: int) -> None:
        self.size = size
        self.cap = cap
        super().__init__(
            f"the answer is over the {cap:,}-byte cap (got {size:,}+ bytes); nothing was parsed. "
            "Raise --max-answer-bytes or ask for a shorter answer"
        )
