"""CLIMB's errors. Each says what was wrong, where, and what to do about it."""

from __future__ import annotations


class ClimbError(Exception):
    """Base of every error CLIMB raises on purpose.

    ``hint`` says what to do; it is printed after the message by the CLI.
    """

    def __init__(self, message: str, *, hint: str = "") -> None:
        super().__init__(message)
        self.message = message
        self.hint = hint

    def __str__(self) -> str:
        return f"{self.message}\n  hint: {self.hint}" if self.hint else self.message


class PluginError(ClimbError):
    """A plugin failed to load, registered something invalid, or clashed with another."""


class ContractError(PluginError):
    """A component does not satisfy the contract of its kind."""


class UnknownComponentError(ClimbError):
    """A spec or call named a component nobody registered."""


class SpecError(ClimbError):
    """A spec is malformed. ``path`` is the YAML path (``planner.timeout_s``), ``line`` its line."""

    def __init__(
        self, message: str, *, path: str = "", line: int | None = None, file: str = "", hint: str = ""
    ) -> None:
        where = ":".join(str(p) for p in (file, line) if p not in ("", None))
        prefix = f"{where}: " if where else ""
        located = f"{prefix}{path}: {message}" if path else f"{prefix}{message}"
        super().__init__(located, hint=hint)
        self.path = path
        self.line = line
        self.file = file


class PDDLError(ClimbError):
    """PDDL that does not parse or does not make sense. ``line`` is 1-based where known."""

    def __init__(self, message: str, *, line: int | None = None, text: str = "", hint: str = "") -> None:
        super().__init__(message, hint=hint)
        self.line = line
        self.text = text


class UnsupportedRequirementError(ClimbError):
    """A domain needs a PDDL requirement the chosen planner lacks."""


class LLMError(ClimbError):
    """A language-model backend failed."""


class LLMConfigurationError(LLMError):
    """The backend is not set up: no key, no model, no server address."""


class LLMConnectionError(LLMError):
    """The model's server could not be reached."""


class LLMTimeoutError(LLMError):
    """The model's server did not answer in time."""


class LLMRateLimitError(LLMError):
    """The model's server refused because of rate limits, after retries."""


class LLMResponseError(LLMError):
    """The model's server answered with an error or something that is not a completion."""


class ReplayMissError(LLMError):
    """A replay cassette has no recorded reply for a request."""


class EnvironmentFault(ClimbError):
    """An environment could not do what was asked for reasons outside the task
    (a simulator crash, a lost robot connection), as opposed to an action failing."""


class BudgetExceeded(ClimbError):
    """A run reached one of its limits (model calls, tokens)."""
