"""The CLIMB loop: build a world model, plan, execute, find where the model was wrong,
repair it, and keep it for the next task.

Per task (``climb.max_rollouts`` rollouts at most)::

    model   <- the stored model (continual) or domain & problem generation
    problem <- this task's problem, from the perceived objects and state
    repeat:
        plan <- planner(domain, problem); validate it against the model
        execute action by action; after each, compare the model's prediction with
        the world (the environment's failure, or grounding functions on the state)
        on a failure or discrepancy: predicate update -> grounding -> plan repair,
        the repaired problem starting from the world as it is now
    goal reached: save the model (continual) and stop

Logical worlds have no continuous state: their feedback is the environment's failure
message. Worlds with continuous state are compared through grounding functions, which
run only in the sandbox.
"""

from __future__ import annotations

import time
from collections import defaultdict
from typing import Any, Mapping

import attrs

from climb_core.errors import (BudgetExceeded, ClimbError, EnvironmentFault, LLMConfigurationError, LLMConnectionError,
                               LLMError, PDDLError)
from climb_core.loop.execution import execute_plan
from climb_core.loop.grounding import Grounder, atom_predicate, rebase_init
from climb_core.llm.session import LLMSession, ModuleFailed
from climb_core.loop.language_modules import (
    Generation,
    ModuleContext,
    generate_domain_and_problem,
    ground_predicates,
    repair_plan,
    state_text,
    update_predicates,
)
from climb_core.loop.language_modules import FAILING_STEP_HEADINGS
from climb_core.pddl.parsing import Simulation
from climb_core.pddl.diagnosis import diagnose_unsolvable
from climb_core.pddl.planning import unsupported_requirements
from climb_core.store.prior import CONFIRMED, RETIRED, LeftOut, left_out, merge_into, relevant_slice, shelf
from climb_core.types import (Discrepancy, Observation, Plan, PlanStatus, Predicate, RunContext, Task, TaskResult, Trace,
                              WorldModel)


@attrs.define
class _Episode:
    """The working state of one task: the model, the problem, and what was spent."""

    system: Any
    run: RunContext
    task: Task
    session: LLMSession
    ctx: ModuleContext
    model: WorldModel
    problem: str
    continuous: bool
    state: Mapping[str, Any]
    steps: list = attrs.Factory(list)
    timings: dict = attrs.Factory(lambda: defaultdict(float))
    last_plan: Plan | None = None
    #: What the model predicted before the failing step and after the executed ones.
    believed_before: frozenset = frozenset()
    believed: frozenset = frozenset()
    #: What those two are, as predicate update heads them: the states around the failing
    #: step only when a step failed (:func:`_rollout` and the surprise learning set it).
    state_headings: tuple[str, str] = ("What the model last predicted", "The state now")
    #: The world's last observation, and the trace of the rollout that solved the task.
    observation: Observation = attrs.Factory(Observation)
    trace: Trace | None = None
    #: The stored model and the slice of it domain generation was shown, when the slice
    #: left something out: what the task ends with is merged back into it (prior.merge_into).
    stored: WorldModel | None = None
    stored_slice: WorldModel | None = None
    #: Per predicate: the grounding function being counted and how often it was
    #: confirmed (from the store, then this task's steps); the predicates whose function
    #: disagreed with the model in this task.
    confirmations: dict = attrs.Factory(dict)
    failed: set = attrs.Factory(set)
    #: Per predicate, the tasks in which the domain mispredicted it (from the store), and
    #: the predicates it mispredicted in this task while their function was verified.
    mispredictions: dict = attrs.Factory(dict)
    mispredicted: set = attrs.Factory(set)

    def confirm(self, names, wrong=(), errors=()) -> None:
        """Count an executed step: the grounding functions of ``names`` agreed with the
        model's prediction, those of ``wrong`` did not, those of ``errors`` raised.

        A disagreement is put on the function (it has failed in this task, and its count
        starts again) unless the function is verified (:data:`~climb_core.store.prior.CONFIRMED`
        confirmations): then the domain is taken to be wrong, the count stays, and the
        predicate is marked mispredicted in this task. An error is always the function's
        failure."""
        by_name = {p.name: p.grounding for p in self.model.predicates if p.grounding}
        for name in set(names) | set(wrong) | set(errors):
            source = by_name.get(name)
            if source is None:
                continue
            was, count = self.confirmations.get(name, (None, 0))
            count = count if was == source else 0
            if name in errors or (name in wrong and count < CONFIRMED):
                self.confirmations[name] = (source, 0)
                self.failed.add(name)
            elif name in wrong:
                self.mispredicted.add(name)
            else:
                self.confirmations[name] = (source, count + 1)

    def confirmed_counts(self, model: WorldModel) -> dict[str, int]:
        """``model``'s confirmation counts: each grounding function's, if it is the one counted."""
        out = {}
        for p in model.predicates:
            was, count = self.confirmations.get(p.name, (None, 0))
            if p.grounding and was == p.grounding and count:
                out[p.name] = count
        return out

    def mispredicted_counts(self, model: WorldModel) -> dict[str, int]:
        """``model``'s misprediction counts: one more for each predicate the domain
        mispredicted in this task. A retired predicate (:data:`~climb_core.store.prior.RETIRED`)
        that this task's model wrote back and did not mispredict starts again from nothing."""
        have = {p.name for p in self.model.predicates}
        out = {}
        for p in model.predicates:
            count = self.mispredictions.get(p.name, 0)
            if p.name in self.mispredicted:
                count += 1
            elif p.name in have and count >= RETIRED:
                count = 0
            if count:
                out[p.name] = count
        return out

    @property
    def hook(self):
        return self.system.host.hook

    def set_model(self, model: WorldModel, reason: str) -> None:
        self.model = model
        self.hook.model_updated(run=self.run, task=self.task, domain=model.domain, predicates=model.predicates, reason=reason)


def run_climb(system, run: RunContext, task: Task) -> TaskResult:
    """Run the CLIMB loop on one task and return how it ended.

    The task fails cleanly, with the reason, when the model cannot be made usable, the
    budget is spent, or the model's backend fails; the store is only ever written with
    a model that solved its task.
    """
    cfg = system.spec.climb
    session = LLMSession.for_task(system, run, task)
    episode: _Episode | None = None
    rollouts = 0
    try:
        episode = _start(system, run, task, session)
        failure = ""
        for rollout in range(1, cfg.max_rollouts + 1):
            rollouts = rollout
            failure = _rollout(episode, rollout)
            if failure is None:
                return _finish(task, session, episode, True, rollouts, "goal reached")
            if rollout < cfg.max_rollouts:
                _repair(episode, failure)
        plural = "s" if cfg.max_rollouts != 1 else ""
        return _finish(task, session, episode, False, rollouts,
                       f"the goal was not reached within {cfg.max_rollouts} rollout{plural}; the last failure: {failure}")
    except BudgetExceeded as exc:
        return _finish(task, session, episode, False, rollouts, f"budget reached: {exc.message}")
    except ModuleFailed as exc:
        return _finish(task, session, episode, False, rollouts, exc.message)
    except EnvironmentFault as fault:
        # The world, not the model, went wrong: no repair is asked for and nothing is
        # saved; the run records the task with what it had done (System.run).
        if episode is not None and fault.partial is not None:
            episode.steps.extend(fault.partial.steps)
        fault.partial = _finish(task, session, episode, False, rollouts, "")
        raise
    except (LLMConfigurationError, LLMConnectionError):
        raise  # not this task's fault: the run stops (System.run) with the message
    except LLMError as exc:
        return _finish(task, session, episode, False, rollouts, f"the language model failed: {exc.message}")


def _finish(task: Task, session: LLMSession, ep: _Episode | None, success: bool, rollouts: int, reason: str) -> TaskResult:
    timings = dict(ep.timings) if ep is not None else {}
    timings["llm"] = session.time_s
    return TaskResult(
        task_id=task.id,
        success=success,
        method="climb",
        rollouts=rollouts,
        steps=tuple(ep.steps) if ep is not None else (),
        plan=ep.last_plan if ep is not None else None,
        reason=reason,
        llm_calls=session.calls,
        usage=session.usage,
        timings=timings,
        scripted=session.scripted, cached_calls=session.cached_calls, cost=session.cost,
    )


# --------------------------------------------------------------------------- start


def _store(system, run: RunContext):
    cfg = system.spec.climb
    if not cfg.store or not cfg.continual:
        return None  # the no-saving baseline starts every task from nothing
    from climb_core.store.model_store import ModelStore

    # "{run_dir}" keeps a run's model beside its log, so that a demo starts afresh.
    return ModelStore(cfg.store.replace("{run_dir}", run.run_dir))


def _start(system, run: RunContext, task: Task, session: LLMSession) -> _Episode:
    env, perception = system.environment, system.perception
    observation = env.reset(task)
    state = perception.perceive(observation)
    objects = tuple(env.objects())
    ctx = ModuleContext(system.suite.domain_description, tuple(system.skills.skills()), task.text, objects,
                        continuous=bool(state))
    store = _store(system, run)
    stored = store.load() if store is not None and store.exists() else None
    prior, missing = stored, LeftOut()
    if stored is not None:
        system.host.hook.model_updated(run=run, task=task, domain=stored.domain, predicates=stored.predicates, reason="loaded")
        if system.spec.climb.prior == "slice":
            prior = relevant_slice(stored, task)
            missing = left_out(stored, prior)
            if missing:
                system.host.hook.model_updated(run=run, task=task, domain=prior.domain, predicates=prior.predicates,
                                               reason=f"sliced: left out {missing} (kept in the store)")
    continuous = bool(state)
    gen = generate_domain_and_problem(session, ctx, state_text(state if continuous else None), prior=prior,
                                      left_out=str(missing) if missing else "", library=stored if missing else None)
    model = WorldModel(gen.domain, gen.predicates, prior.version if prior and prior.domain == gen.domain else 0,
                       prior.task if prior and prior.domain == gen.domain else "")
    episode = _Episode(system, run, task, session, ctx, model, gen.problem, continuous, state, observation=observation,
                       stored=stored if missing else None, stored_slice=prior if missing else None)
    if stored is not None:  # the counts go on from the store's, for unchanged functions
        episode.confirmations = {p.name: (p.grounding, stored.confirmations.get(p.name, 0))
                                 for p in stored.predicates if p.grounding}
        episode.mispredictions = dict(stored.mispredicted)
    episode.set_model(model, "reused" if prior is not None and prior.domain == gen.domain else "generated")
    if continuous:
        _ground_and_rebase(episode)
    return episode


# --------------------------------------------------------------------------- rollout


def _rollout(ep: _Episode, rollout: int) -> str | None:
    """One rollout: plan, validate, execute. ``None`` when the goal is reached, else
    the failure, in words, for the repair."""
    system = ep.system
    ep.state_headings = ("What the model last predicted", "The state now")
    missing = unsupported_requirements(frozenset(system.planner.supported_requirements), ep.model.domain)
    if missing:
        return f"the planner cannot take the domain's requirements {' '.join(missing)}; use only {' '.join(ep.ctx.requirements)}"
    result = system.planner.solve(ep.model.domain, ep.problem)
    ep.timings["planning"] += result.time_s
    validation = system.validator.validate(ep.model.domain, ep.problem, result.plan) if result.solved else None
    system.host.hook.plan_found(run=ep.run, task=ep.task, rollout=rollout, result=result, validation=validation)
    if not result.solved:
        ep.last_plan = None
        failure = f"the planner found no plan ({result.status.value}): {result.message}"
        if result.status is PlanStatus.UNSOLVABLE:
            # "Unsolvable" alone leaves the model guessing; say which goal atoms can never
            # hold and what they wait on, so that plan repair fixes the cause.
            started = time.perf_counter()
            why = diagnose_unsolvable(ep.model.domain, ep.problem)
            ep.timings["planning"] += time.perf_counter() - started
            if why is not None:
                failure += "\n" + why.text()
        return failure
    if validation is not None and not validation.valid:
        ep.last_plan = result.plan
        return f"the plan is not valid in the world model itself: {validation.reason}"
    ep.last_plan = result.plan

    start_problem, start_state, start_atoms = ep.problem, ep.state, ep.observation.atoms
    expected = Simulation(ep.model.domain, ep.problem)
    grounder = Grounder(system.sandbox()) if ep.continuous else None
    check = StepCheck(ep, expected, grounder, _compared(ep.model), result.plan, own=Simulation(ep.model.domain, ep.problem))
    done = execute_plan(system, ep.run, ep.task, result.plan, rollout, check)
    ep.timings["execution"] += done.execution_s
    ep.timings["perception"] += done.perception_s
    ep.steps.extend(done.steps)
    ep.state, ep.observation = done.state, done.observation
    if done.discrepancy is None and system.environment.goal_reached():
        ep.trace = Trace(ep.task.id, start_problem, result.plan.actions,
                         (start_state, *done.states) if ep.continuous else (),
                         (start_atoms, *done.atoms) if any(done.atoms) or start_atoms else ())
        if check.surprises:
            # Learn against the model's own prediction of the whole plan, not the one
            # restarted from the world at a surprise (which already holds the surprise).
            ep.believed = ep.believed_before = check.own.atoms()
            ep.state_headings = ("The state the model predicted after the task", "The state after the task")
            _learn_from_surprises(ep, check.surprises)
        _save_solved(ep)
        return None
    # What the model believed before the failing step, and believes now: the repair's
    # problem must start from the world as it is after the executed actions.
    ep.believed = check.expected.atoms()
    found_by_check = done.discrepancy is not None and check.step == done.discrepancy.step
    ep.believed_before = check.atoms_before if found_by_check else ep.believed
    if done.discrepancy is None:
        ep.state_headings = ("The state the model predicts after the plan", "The state after the plan")
        return (f"all {len(result.plan)} actions of the plan executed, but the task's goal does not hold in the world; "
                f"the plan was:\n{_numbered(result.plan)}")
    d = done.discrepancy
    ep.state_headings = FAILING_STEP_HEADINGS
    executed = _numbered(Plan(result.plan.actions[: d.step])) or "(none)"
    return (f"step {d.step + 1} of the plan, {d.action}, went wrong: {d.message}.\n"
            f"The steps before it executed as planned:\n{executed}")


def _compared(model: WorldModel) -> frozenset[str]:
    """The predicates execution compares with the world: those with a grounding
    function, but for the ones on the shelf (:func:`climb_core.store.prior.shelf`: no
    action mentions them and they are carried only for the library)."""
    return frozenset(p.name for p in model.predicates if p.grounding) - shelf(model)


@attrs.define
class StepCheck:
    """The check after each executed action of a rollout: step the model's simulation
    with the action and compare what it predicts with the world.

    Logical worlds are compared through the simulation alone (the model must accept
    the action); continuous worlds also through the grounding functions on the perceived
    state, for the predicates that have one. It is called only after actions the world
    carried out: a failed action leaves the model's prediction where it was.

    :param episode: the task's working state (its ``state`` is kept current).
    :param expected: the model's simulation of the plan so far.
    :param grounder: evaluates grounding functions in the sandbox (``None``: a logical world).
    :param grounded: the predicates compared with the world: those with a grounding
        function, but for the ones on the shelf (:func:`_compared`).
    :param plan: the plan being executed: a surprise (a fact the model did not predict,
        with nothing it expected missing) stops execution only when the rest of the plan
        no longer applies from what the world shows.
    """

    episode: _Episode
    expected: Simulation
    grounder: Grounder | None
    grounded: frozenset[str]
    plan: Plan = attrs.Factory(Plan)
    #: The step last checked, and what the model predicted before it (for the repair).
    step: int | None = None
    atoms_before: frozenset = frozenset()
    #: Surprises execution went on past, to learn from once the task is solved.
    surprises: list = attrs.Factory(list)
    #: The model's own prediction of the plan from its start, never restarted from what
    #: the world shows: what the model is taught against after a surprise.
    own: Simulation | None = None

    def __call__(self, step: int, action, observation, state: Mapping[str, Any]) -> Discrepancy | None:
        """The discrepancy ``action`` (step ``step``) shows, or ``None`` when the world agrees with the model."""
        ep, expected = self.episode, self.expected
        self.atoms_before, self.step = expected.atoms(), step
        predicted = expected.apply(action)
        if self.own is not None and self.own is not expected:
            self.own.apply(action)
        ep.state = state
        if not predicted.ok:
            return Discrepancy(step, action, f"the world model itself rejects {action}: {predicted.message}")
        if self.grounder is None:
            return None
        perceived, errors = self.grounder.atoms(ep.model.domain, ep.problem, ep.model.predicates, state)
        if errors:
            ep.confirm((), (), errors)
            return Discrepancy(step, action, "grounding functions failed on the perceived state: "
                               + "; ".join(f"{n}: {m}" for n, m in errors.items()))
        perceived = frozenset(a for a in perceived if atom_predicate(a) in self.grounded)
        wanted = {a for a in expected.atoms() if atom_predicate(a) in self.grounded}
        miss, extra = tuple(sorted(wanted - perceived)), tuple(sorted(perceived - wanted))
        wrong = {atom_predicate(a) for a in (*miss, *extra)}
        ep.confirm(self.grounded - wrong, wrong)
        if miss or extra:
            parts = []
            if miss:
                parts.append(f"the model expected {' '.join(miss)}, which the world does not show")
            if extra:
                parts.append(f"the world shows {' '.join(extra)}, which the model did not expect")
            found = Discrepancy(step, action, f"after {action}: " + "; ".join(parts), miss, extra)
            if not miss and ep.system.spec.climb.learn_from_surprises:
                resumed = self._resumed(perceived, step)
                if resumed is not None:  # a surprise that does not matter to this plan
                    self.surprises.append(found)
                    self.expected = resumed
                    return None
            return found
        return None

    def _resumed(self, perceived: frozenset, step: int) -> Simulation | None:
        """The model's simulation restarted from what the world shows now (the model's
        belief, its grounded atoms replaced by the perceived ones), when the rest of the
        plan still applies from there; ``None`` when it does not."""
        ep, expected = self.episode, self.expected
        every = [f.name for f in expected.problem.fluents]
        now = rebase_init(rebase_init(ep.problem, expected.atoms(), every), perceived, self.grounded)
        try:
            trial = Simulation(ep.model.domain, now)
            if not all(trial.apply(a).ok for a in self.plan.actions[step + 1:]):
                return None
            return Simulation(ep.model.domain, now)
        except PDDLError:
            return None


def _learn_from_surprises(ep: _Episode, surprises: list) -> None:
    """The task is solved, but the world showed facts the model did not predict: learn
    from them now (predicate update, grounding, repair), without a new rollout. The
    repaired model is kept only if it still explains this task's execution; a module
    that fails or a spent budget leaves the solving model as it is."""
    from climb_core.store.traces import check_trace

    failure = ("the task was solved: every action executed and the goal holds. But the world showed facts the "
               "model did not predict:\n" + "\n".join(f"- step {d.step + 1} {d.action}: {d.message}" for d in surprises)
               + "\nUpdate the model so that it predicts them; the plan itself was right.")
    solved = ep.model
    try:
        _repair(ep, failure)
    except (ModuleFailed, BudgetExceeded, LLMError) as exc:
        if isinstance(exc, (LLMConfigurationError, LLMConnectionError)):
            raise
        ep.model = solved
        ep.hook.model_updated(run=ep.run, task=ep.task, domain=solved.domain, predicates=solved.predicates,
                              reason=f"kept: learning from the surprise failed ({exc.message})")
        return
    verdict = check_trace(ep.model, ep.trace, ep.system.sandbox() if ep.continuous else None) if ep.trace else None
    if verdict is not None and not verdict.ok:
        ep.set_model(solved, f"kept: the update from the surprise contradicts this task's execution ({verdict})")


def _numbered(plan: Plan) -> str:
    return "\n".join(f"{i + 1}. {a}" for i, a in enumerate(plan.actions))


def _save_solved(ep: _Episode) -> None:
    """:func:`_save`, for a task that is solved whatever saving does: a module or check
    that fails while the model is reconciled with earlier traces keeps the store as it
    was and says so, and the task stays solved with its rollouts and steps."""
    try:
        _save(ep)
    except (LLMConfigurationError, LLMConnectionError, EnvironmentFault):
        raise
    except ClimbError as exc:
        ep.hook.model_updated(run=ep.run, task=ep.task, domain=ep.model.domain, predicates=ep.model.predicates,
                              reason=f"not saved: saving the model failed ({exc.message}); the stored version stays current")


def _save(ep: _Episode) -> None:
    """Keep the model that solved the task, with the task's trace, unless it contradicts
    the trace of a task solved before: a model that forgets what it learned is not kept
    (the stored version stays current)."""
    store = _store(ep.system, ep.run)
    if store is None:
        return
    from climb_core.store.traces import check_traces

    model, note = ep.model, f"solved {ep.task.id}"
    if ep.stored is not None and ep.stored_slice is not None:
        # The task saw a slice of the stored model: keep the union, the left-out parts unchanged.
        try:
            model = merge_into(ep.stored, ep.stored_slice, ep.model)
            note += f"; kept from version {ep.stored.version}: {left_out(ep.stored, ep.stored_slice)}"
        except PDDLError as exc:
            note += f"; the parts left out of the slice do not fit this model ({exc.message}) and are not kept"
    earlier = [t for t in store.traces() if t.task_id != ep.task.id]
    sandbox = ep.system.sandbox() if ep.continuous else None
    broken = [v for v in check_traces(model, earlier, sandbox) if not v.ok]
    if broken and ep.system.spec.climb.repair_contradictions:
        repaired, still = _reconcile(ep, model, broken, earlier)
        if repaired is not None:
            model, broken = repaired, []
            note += "; repaired to explain the earlier tasks' traces"
        else:
            broken = still or broken
    if broken:
        why = "; ".join(str(v) for v in broken)
        ep.hook.model_updated(run=ep.run, task=ep.task, domain=model.domain, predicates=model.predicates,
                              reason=f"not saved: it contradicts what earlier tasks showed ({why})")
        return
    model = attrs.evolve(model, confirmations=ep.confirmed_counts(model), mispredicted=ep.mispredicted_counts(model))
    saved = store.save(model, ep.task.id, note=note)
    if ep.trace is not None:
        store.save_trace(ep.trace)
    ep.model = saved
    ep.hook.model_updated(run=ep.run, task=ep.task, domain=saved.domain, predicates=saved.predicates, reason="saved")


#: How often a model that contradicts earlier tasks' traces goes back to plan repair,
#: each time with what it still contradicts.
CONTRADICTION_REPAIRS = 2


def _reconcile(ep: _Episode, model: WorldModel, broken: list, earlier: list) -> tuple[WorldModel | None, list]:
    """The model that solved the task contradicts what earlier tasks showed: ask the
    language model (plan repair, no rollout) for a domain that explains those executions
    too, up to :data:`CONTRADICTION_REPAIRS` times, each with what is still contradicted.
    A repair is kept only if it explains every earlier trace and this task's; otherwise
    ``(None, what the last repair still contradicts)``. A module that fails or a spent
    budget keeps nothing, and the solved task stays solved."""
    from climb_core.store.traces import check_traces

    current = _world_now(ep)
    traces = [*earlier, *([ep.trace] if ep.trace is not None else [])]
    sandbox = ep.system.sandbox() if ep.continuous else None
    for _ in range(CONTRADICTION_REPAIRS):
        failure = ("this task was solved, but the world model it ended with contradicts what earlier tasks showed when "
                   "it is replayed on their recorded executions:\n" + "\n".join(f"- {v}" for v in broken)
                   + "\nRepair the domain so that it also explains those executions, keeping what this task needed: an "
                   "action the world carried out must be applicable in the model, and what the model predicts after it "
                   "must be what the world showed. Use only the predicates the model has.")
        try:
            gen = repair_plan(ep.session, ep.ctx, model, ep.problem, failure, (), current)
        except (ModuleFailed, BudgetExceeded, LLMError) as exc:
            if isinstance(exc, (LLMConfigurationError, LLMConnectionError)):
                raise
            return None, []
        model = WorldModel(gen.domain, gen.predicates)
        if ep.continuous and any(not p.grounding for p in model.predicates):
            return None, []  # it needs predicates nobody has grounded: not checkable against the traces
        broken = [v for v in check_traces(model, traces, sandbox) if not v.ok]
        if not broken:
            ep.hook.model_updated(run=ep.run, task=ep.task, domain=model.domain, predicates=model.predicates,
                                  reason="repaired to explain the earlier tasks' traces")
            return model, []
    return None, broken


# --------------------------------------------------------------------------- repair


def _world_now(ep: _Episode) -> str:
    """The world as plan repair is shown it: the perceived state, or in a logical world
    what the model predicts after the executed steps."""
    if ep.continuous:
        return state_text(ep.state)
    return ("(the world reports no continuous state) After the executed steps, the world model predicts: "
            + (" ".join(sorted(ep.believed)) or "(none)"))


def _repair(ep: _Episode, failure: str) -> None:
    """Predicate update, grounding of what is new, and plan repair from the world as it is now."""
    believed, before = ep.believed, ep.believed_before
    current = _world_now(ep)
    if ep.continuous:
        before_text = f"The model predicted: {' '.join(sorted(before))}"
        after_text = current
    else:
        before_text = "The model predicted these atoms: " + (" ".join(sorted(before)) or "(none)")
        after_text = (("the failing action changed nothing in the world; " if ep.state_headings == FAILING_STEP_HEADINGS
                       else "") + "the atoms the model predicts after the steps that did execute: "
                      + (" ".join(sorted(believed)) or "(none)"))
    new_predicates: tuple[Predicate, ...] = ()
    if ep.last_plan is not None:  # a plan ran (or was rejected): ask what the model missed
        update = update_predicates(ep.session, ep.ctx, ep.model, ep.problem, ep.last_plan, failure, before_text, after_text,
                                   ep.state_headings)
        new_predicates = update.predicates
        if ep.continuous and new_predicates:
            new_predicates = _ground_unverified(ep, new_predicates)
    gen: Generation = repair_plan(ep.session, ep.ctx, ep.model, ep.problem, failure, new_predicates, current)
    ep.problem = gen.problem
    ep.set_model(WorldModel(gen.domain, gen.predicates), "repaired")
    if ep.continuous:
        _ground_and_rebase(ep)


def _ground(ep: _Episode, predicates: tuple[Predicate, ...]) -> tuple[Predicate, ...]:
    """``predicates`` with grounding functions the model wrote and the sandbox ran on
    the current state without error."""
    grounder = Grounder(ep.system.sandbox())

    def test(sources):
        library = {p.name: p.grounding for p in ep.model.predicates if p.grounding}  # callable by name
        return grounder.test(ep.model.domain, ep.problem, predicates, sources, ep.state, library)

    sources = ground_predicates(ep.session, ep.ctx, predicates, [p for p in ep.model.predicates if p.grounding], ep.state, test)
    return tuple(attrs.evolve(p, grounding=sources[p.name]) for p in predicates)


def _ground_unverified(ep: _Episode, predicates: tuple[Predicate, ...]) -> tuple[Predicate, ...]:
    """``predicates`` with grounding functions: a predicate the model already has, with
    the same parameter types and a function confirmed :data:`~climb_core.store.prior.CONFIRMED`
    times that did not fail in this task, keeps its function (and its description); the
    model is asked only for the others, new or failed."""
    counts = ep.confirmed_counts(ep.model)
    verified = {p.name: p for p in ep.model.predicates if counts.get(p.name, 0) >= CONFIRMED and p.name not in ep.failed}
    kept = {p.name: verified[p.name] for p in predicates if p.name in verified
            and [a.type for a in p.parameters] == [a.type for a in verified[p.name].parameters]}
    todo = tuple(p for p in predicates if p.name not in kept)
    grounded = {p.name: p for p in _ground(ep, todo)} if todo else {}
    return tuple(grounded.get(p.name) or attrs.evolve(p, description=kept[p.name].description, grounding=kept[p.name].grounding)
                 for p in predicates)


def _ground_and_rebase(ep: _Episode) -> None:
    """Give every predicate of the model a grounding function that runs on the current
    state, and set the problem's initial state to what they perceive now.

    The functions are evaluated once; only when a predicate has none, or a function
    fails on the state (a stored one meeting a state it was not written for, or calling
    one the task's model no longer has), are functions written and evaluated again, so
    that the task goes on with new functions instead of ending on the old one's error."""
    grounder = Grounder(ep.system.sandbox())
    perceived, failing = frozenset(), {}
    if any(p.grounding for p in ep.model.predicates):
        perceived, failing = grounder.atoms(ep.model.domain, ep.problem, ep.model.predicates, ep.state)
        if failing:
            ep.confirm((), (), failing)
            ep.hook.model_updated(run=ep.run, task=ep.task, domain=ep.model.domain, predicates=ep.model.predicates,
                                  reason="grounding functions fail on the state and are written again: "
                                  + "; ".join(f"{n}: {m}" for n, m in sorted(failing.items())))
    todo = tuple(p for p in ep.model.predicates if not p.grounding or p.name in failing)
    if todo:
        grounded = {p.name: p.grounding for p in _ground(ep, todo)}
        preds = tuple(attrs.evolve(p, grounding=grounded.get(p.name, p.grounding)) for p in ep.model.predicates)
        ep.set_model(attrs.evolve(ep.model, predicates=preds), "grounded")
        perceived, errors = grounder.atoms(ep.model.domain, ep.problem, ep.model.predicates, ep.state)
        if errors:
            raise ModuleFailed("grounding functions failed on the perceived state: "
                               + "; ".join(f"{n}: {m}" for n, m in errors.items()))
    try:
        ep.problem = rebase_init(ep.problem, perceived, [p.name for p in ep.model.predicates if p.grounding])
    except PDDLError as exc:  # pragma: no cover - the problem passed the checks already
        raise ClimbError(f"could not set the problem's initial state: {exc.message}") from exc
