"""FurnLift step rules as pure functions of one joint step's facts: success, rewards, counters.

These follow the code that produced the paper's numbers (Cordial Sync's ``FurnLiftNApartStateEpisode``), read as
facts, not copied:

- the pickup conditions are judged on the state *before* the joint step: the TV is visible to every agent and
  every pair of agents is at least ``min_pickup_distance`` grid steps apart (Manhattan);
- the TV is lifted when the conditions hold and every agent chooses Pickup; each agent then gets
  ``success_reward`` (+1) and no step penalty, and the episode ends;
- otherwise each agent gets ``step_penalty`` (-0.01), plus ``failed_action_penalty`` (-0.02) when its action
  fails; a Pickup on a step that does not lift the TV never runs in the simulator, fails, and costs
  ``failed_pickup_penalty`` (-0.1) on top: -0.13 in all (the -0.1 is not in the paper);
- counters: a *missed pickup* is a joint step on which the conditions held but not every agent chose Pickup
  (one per joint step); a *failed pickup* is one agent's Pickup on a step that did not lift the TV, also
  counted by cause (*distance*: the agents were too close; *visibility*: the TV was not visible to all; a
  Pickup whose partner did not pick up counts in neither cause, as in Cordial Sync's code); *failed actions* are
  all actions that failed (failed pickups included, as they carry the failed-action penalty) and *failed
  moves* the navigation actions among them (blocked by walls, furniture or the other agent).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

from colman.errors import ConfigError

PICKUP = "Pickup"
PASS = "Pass"

#: Actions per agent, by ``TaskConfig.action_set``. The first five are in Cordial Sync's order in both sets, so a
#: policy's action index means the same thing in both; the paper's two strafing moves come last.
ACTION_SETS: dict[str, tuple[str, ...]] = {
    "code": ("MoveAhead", "RotateLeft", "RotateRight", PASS, PICKUP),
    "paper": ("MoveAhead", "RotateLeft", "RotateRight", PASS, PICKUP, "MoveLeft", "MoveRight"),
}


def action_names(action_set: str) -> tuple[str, ...]:
    if action_set not in ACTION_SETS:
        raise ConfigError(f"unknown action set {action_set!r}; use one of {', '.join(ACTION_SETS)}")
    return ACTION_SETS[action_set]


def manhattan_steps(a: Sequence[int], b: Sequence[int]) -> int:
    """Manhattan distance in grid steps between two grid cells (ix, iz)."""
    return abs(int(a[0]) - int(b[0])) + abs(int(a[1]) - int(b[1]))


@dataclass(frozen=True)
class PickupConditions:
    """What the pickup rule looks at, judged on the state before a joint step."""

    visible: tuple[bool, ...]  # the TV is visible to agent i
    far_enough: bool  # every pair of agents is >= min_pickup_distance grid steps apart

    @property
    def visible_to_all(self) -> bool:
        return all(self.visible)

    @property
    def hold(self) -> bool:
        return self.visible_to_all and self.far_enough


def pickup_conditions(visible: Sequence[bool], cells: Sequence[Sequence[int]], min_distance: int) -> PickupConditions:
    """The pickup conditions from per-agent TV visibility and grid cells."""
    far = all(
        manhattan_steps(cells[i], cells[j]) >= min_distance for i in range(len(cells)) for j in range(i + 1, len(cells))
    )
    return PickupConditions(visible=tuple(bool(v) for v in visible), far_enough=far)


def lifts(actions: Sequence[str], cond: PickupConditions) -> bool:
    """True when this joint step lifts the TV: the conditions hold and every agent chose Pickup."""
    return cond.hold and all(a == PICKUP for a in actions)


@dataclass(frozen=True)
class RewardRules:
    success_reward: float = 1.0
    step_penalty: float = -0.01
    failed_action_penalty: float = -0.02
    failed_pickup_penalty: float = -0.1

    @classmethod
    def from_config(cls, task: object) -> RewardRules:
        return cls(
            success_reward=task.success_reward,  # type: ignore[attr-defined]
            step_penalty=task.step_penalty,  # type: ignore[attr-defined]
            failed_action_penalty=task.failed_action_penalty,  # type: ignore[attr-defined]
            failed_pickup_penalty=task.failed_pickup_penalty,  # type: ignore[attr-defined]
        )


@dataclass(frozen=True)
class StepOutcome:
    """Rewards and counter increments of one joint step (per-agent tuples are indexed by agent)."""

    lifted: bool
    rewards: tuple[float, ...]
    action_success: tuple[bool, ...]
    missed_pickup: int
    failed_pickups: tuple[int, ...]
    failed_pickups_distance: tuple[int, ...]
    failed_pickups_visibility: tuple[int, ...]
    failed_actions: tuple[int, ...]
    failed_moves: tuple[int, ...]


def judge_step(
    actions: Sequence[str],
    cond: PickupConditions,
    moved_ok: Sequence[bool | None],
    rules: RewardRules = RewardRules(),
) -> StepOutcome:
    """Judge one joint step.

    actions: each agent's action name. cond: the pickup conditions before the step.
    moved_ok: the simulator's ``lastActionSuccess`` of each agent's non-Pickup action on a step that did not lift
    the TV (ignored for Pickups, which never run, and on the lifting step, where nothing else runs).
    """
    n = len(actions)
    if lifts(actions, cond):
        zeros = (0,) * n
        return StepOutcome(True, (rules.success_reward,) * n, (True,) * n, 0, zeros, zeros, zeros, zeros, zeros)
    rewards, ok, fp, fpd, fpv, fa, fm = [], [], [], [], [], [], []
    for a, moved in zip(actions, moved_ok, strict=True):
        pickup = a == PICKUP
        success = False if pickup else bool(moved)
        r = rules.step_penalty
        if not success:
            r += rules.failed_action_penalty
        if pickup:
            r += rules.failed_pickup_penalty
        rewards.append(r)
        ok.append(success)
        fp.append(int(pickup))
        fpd.append(int(pickup and not cond.far_enough))
        fpv.append(int(pickup and not cond.visible_to_all))
        fa.append(int(not success))
        fm.append(int(not success and not pickup))
    missed = int(cond.hold)  # the conditions held but not every agent picked up (else it would have lifted)
    return StepOutcome(
        False, tuple(rewards), tuple(ok), missed, tuple(fp), tuple(fpd), tuple(fpv), tuple(fa), tuple(fm)
    )


@dataclass
class EpisodeCounters:
    """Running totals of one episode; ``agent_steps`` counts both agents (Cordial Sync's episode length)."""

    n_agents: int = 2
    agent_steps: int = 0
    lifted: bool = False
    missed_pickups: int = 0
    failed_pickups: int = 0
    failed_pickups_distance: int = 0
    failed_pickups_visibility: int = 0
    failed_actions: int = 0
    failed_moves: int = 0
    returns: list[float] = field(default_factory=list)

    def __post_init__(self) -> None:
        if not self.returns:
            self.returns = [0.0] * self.n_agents

    def add(self, out: StepOutcome) -> None:
        self.agent_steps += len(out.rewards)
        self.lifted = self.lifted or out.lifted
        self.missed_pickups += out.missed_pickup
        self.failed_pickups += sum(out.failed_pickups)
        self.failed_pickups_distance += sum(out.failed_pickups_distance)
        self.failed_pickups_visibility += sum(out.failed_pickups_visibility)
        self.failed_actions += sum(out.failed_actions)
        self.failed_moves += sum(out.failed_moves)
        self.returns = [r + x for r, x in zip(self.returns, out.rewards, strict=True)]
