"""The one error type for bad user input: the CLI prints its message and exits with 2."""


class InputError(ValueError):
    """Bad input from a user file or option; the message is one sentence naming the
    file, the field and what was expected."""

    def __init__(self, message: str, source: str | None = None):
        self.source = source
        super().__init__(f"{source}: {message}" if source else message)
