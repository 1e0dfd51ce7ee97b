"""The error types the CLI turns into one sentence: bad input exits with 2, a failed LLM call with 1."""


class InputError(ValueError):
    """Bad input from a user file or option; the message is one sentence naming the
    file, the field and what was expected."""

    def __init__(self, message: str, source: str | None = None):
        self.source = source
        super().__init__(f"{source}: {message}" if source else message)


class LLMError(RuntimeError):
    """An LLM endpoint failed (unreachable, timed out, refused) or never gave a usable
    plan; the message says which endpoint and why, and never holds an API key."""
