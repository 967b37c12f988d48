"""What model calls cost, in US dollars, from litellm's cost map (its bundled copy, offline).

litellm keeps a table of every model's price per prompt and completion token. A model
the table does not know (a local server, a relay, a fine-tune) has no price: its cost
is ``None``, and reports say "unknown" rather than 0. Scripted replies and replies from
the disk cache cost nothing.
"""

from __future__ import annotations

import functools
import os

from climb_core.types import LLMResponse, TokenUsage


@functools.lru_cache(maxsize=256)
def _per_token(model: str) -> tuple[float, float, float] | None:
    """USD per prompt token, per completion token, and per prompt token read from the
    provider's prompt cache."""
    try:
        # Without this, importing litellm fetches its cost map over the network.
        os.environ.setdefault("LITELLM_LOCAL_MODEL_COST_MAP", "True")
        import litellm

        million = 1_000_000
        p, c = litellm.cost_per_token(model=model, prompt_tokens=million, completion_tokens=million)
        cached, _ = litellm.cost_per_token(model=model, prompt_tokens=million, cache_read_input_tokens=million)
        return float(p) / million, float(c) / million, float(cached) / million
    except Exception:  # a model the table does not know, or litellm not installed
        return None


def price(model: str, usage: TokenUsage) -> float | None:
    """The cost of ``usage`` tokens of ``model`` in USD, or ``None`` when the model has no price."""
    if usage.total_tokens == 0:
        return 0.0
    if not model:
        return None
    rates = _per_token(model)
    if rates is None:
        return None
    cached = min(usage.cached_prompt_tokens, usage.prompt_tokens)
    return rates[0] * (usage.prompt_tokens - cached) + rates[2] * cached + rates[1] * usage.completion_tokens


def response_cost(response: LLMResponse) -> float | None:
    """What one reply cost: nothing when scripted or cached, else its tokens' price."""
    if response.scripted or response.cached:
        return 0.0
    return price(response.model, response.usage)


def add(total: float | None, cost: float | None) -> float | None:
    """A sum of costs that stays unknown once one part is."""
    return None if total is None or cost is None else total + cost


def money(cost: float | None) -> str:
    """``0.0123 USD``, or ``unknown`` (no price in litellm's cost map)."""
    return "unknown" if cost is None else f"{cost:.4f} USD"
