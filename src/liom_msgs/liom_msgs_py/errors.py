"""The error raised for a message that cannot be used."""

__all__ = ['MessageError']


class MessageError(ValueError):
    """A message field has the wrong size, a non-finite value or an inconsistent key.

    The text names the message type and field, so a node can log it as the reason it dropped the
    message.
    """
