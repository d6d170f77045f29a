"""The one error type that decoding raises."""


class ProtoError(ValueError):
    """A payload that is not a valid message of the expected type.

    ``kind`` is a short machine-readable reason (``garbage``, ``version``, ``missing_field``,
    ``dtype``, ``shape``, ``non_finite``, ``type``, ``value``) used to count errors by kind;
    the message names the offending field.
    """

    def __init__(self, kind: str, message: str):
        super().__init__(f"{kind}: {message}")
        self.kind = kind
