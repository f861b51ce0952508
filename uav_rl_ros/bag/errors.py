"""The one exception type of the bag layer: a bad, foreign or damaged bag."""


class BagError(Exception):
    """A bag cannot be written or read; the message is one line naming the file."""

    def __init__(self, message: str):
        # Users see this text as-is, so it must stay one line.
        super().__init__(' '.join(str(message).split()))


class CdrError(BagError):
    """A CDR payload does not match the layout of the type it is decoded as."""
