"""Talking to the language model during one task: budgets, logs, and asking again.

Every CLIMB module asks through an :class:`LLMSession`, which counts calls, tokens,
cost and model seconds against the task's and the run's budgets, tells observers (``llm_called``) so that every prompt and
reply reaches the run log, and re-asks with the error when a reply cannot be used.
"""

from __future__ import annotations

import time
from typing import Callable, TypeVar

from climb_core.llm.cost import add, money, response_cost
from climb_core.errors import BudgetExceeded, ClimbError, PDDLError
from climb_core.types import LLMRequest, LLMResponse, Message, RunContext, Task, TokenUsage

T = TypeVar("T")


class LLMSession:
    """The model calls of one task."""

    def __init__(self, backend, hook, run: RunContext, task: Task, *, max_calls: int | None = None,
                 max_tokens: int | None = None, max_fix_attempts: int = 3, temperature: float | None = None,
                 max_cost: float | None = None, spent: float | None = 0.0) -> None:
        self.backend = backend
        self.hook = hook
        self.run = run
        self.task = task
        self.max_calls = max_calls
        self.max_tokens = max_tokens
        self.max_fix_attempts = max_fix_attempts
        self.temperature = temperature
        self.calls = 0
        self.usage = TokenUsage()
        self.time_s = 0.0
        self.scripted = False
        self.cached_calls = 0
        #: The run's budget in USD (``climb.max_cost``) and what its earlier tasks spent.
        self.max_cost = max_cost
        self.spent = spent
        #: What this task's calls cost in USD; ``None`` once a reply had no known price.
        self.cost: float | None = 0.0

    @classmethod
    def for_task(cls, system, run: RunContext, task: Task) -> "LLMSession":
        """The session of one task of ``system``'s run, with the spec's budgets
        (``climb.max_llm_calls``, ``max_tokens``, ``max_cost``) and the run's spending so far."""
        cfg = system.spec.climb
        return cls(system.llm, system.host.hook, run, task, max_calls=cfg.max_llm_calls, max_tokens=cfg.max_tokens,
                   max_fix_attempts=cfg.max_fix_attempts, max_cost=getattr(cfg, "max_cost", None),
                   spent=getattr(system, "run_cost", 0.0))

    def complete(self, module: str, messages: list[Message]) -> LLMResponse:
        """One call, within the budget; raises :class:`BudgetExceeded` when it is spent."""
        if self.max_calls is not None and self.calls >= self.max_calls:
            raise BudgetExceeded(f"the task reached its budget of {self.max_calls} model calls",
                                 hint="raise climb.max_llm_calls in the spec")
        if self.max_tokens is not None and self.usage.total_tokens >= self.max_tokens:
            raise BudgetExceeded(f"the task reached its budget of {self.max_tokens} tokens "
                                 f"({self.usage.total_tokens} used)", hint="raise climb.max_tokens in the spec")
        if self.max_cost is not None:
            total = add(self.spent, self.cost)
            if total is None:
                raise BudgetExceeded(f"the run has a budget of climb.max_cost = {self.max_cost} USD, but a reply's cost "
                                     "is unknown (its model has no price in litellm's cost map)",
                                     hint="remove climb.max_cost for a model without a price, or bound the run "
                                     "with climb.max_tokens")
            if total >= self.max_cost:
                raise BudgetExceeded(f"the run reached its budget of climb.max_cost = {self.max_cost} USD "
                                     f"({money(total)} spent)", hint="raise climb.max_cost in the spec")
        request = LLMRequest(tuple(messages), temperature=self.temperature, module=module)
        start = time.perf_counter()
        response = self.backend.complete(request)
        self.time_s += time.perf_counter() - start
        self.calls += 1
        self.usage = self.usage + response.usage
        self.scripted = self.scripted or response.scripted
        self.cached_calls += bool(response.cached)
        self.cost = add(self.cost, response_cost(response))
        self.hook.llm_called(run=self.run, task=self.task, request=request, response=response)
        return response

    def ask(self, module: str, messages: list[Message], parse: Callable[[str], T], what: str) -> T:
        """Ask, and while the reply cannot be used, say why and ask again (bounded).

        :param parse: reads the reply; raises a :class:`ClimbError` (a reply error, a PDDL
            error, a grounding error) whose message is sent back to the model.
        :param what: what the reply must contain, for the re-asking message.
        """
        messages = list(messages)
        last_error = ""
        for attempt in range(self.max_fix_attempts + 1):
            response = self.complete(module, messages)
            try:
                return parse(response.text)
            except BudgetExceeded:
                raise
            except (ClimbError, PDDLError) as exc:
                last_error = exc.message
            except Exception as exc:  # a parser's own bug must not escape as an untyped error
                last_error = f"the reply could not be read ({type(exc).__name__}: {exc})"
            messages += [
                Message("assistant", response.text),
                Message("user", f"Your reply could not be used:\n{last_error}\n\nReply again with {what}, fixing this."),
            ]
        raise ModuleFailed(f"{module}: no usable reply after {self.max_fix_attempts + 1} attempts; the last problem: {last_error}",
                           hint="see the run log for every prompt and reply")


class ModuleFailed(ClimbError):
    """A CLIMB module got no usable reply within its attempts."""
