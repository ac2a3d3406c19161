"""A3C and DAgger training settings."""

from __future__ import annotations

from dataclasses import dataclass

from colman.config.core import ConfigBase, option
from colman.errors import ConfigError
from colman.scenes import resolve_scenes

#: what ``--trainer batched`` runs when --rollout, --algo and --ppo-minibatches are left at 0 / auto (with the
#: defaults --envs 8 and --ppo-epochs 2): the recipe that reached hogwild's 20-minute validation success soonest on
#: the same cores in bench/learn.py (docs/train.md, "Learning per hour")
BATCHED_RECIPE = {"rollout": 10, "algo": "ppo", "ppo_minibatches": 4}


@dataclass(frozen=True)
class A3CConfig(ConfigBase):
    section = "train"

    episodes: int = option(100_000, "Training episodes in total, over all workers.", min=1)
    workers: int = option(
        0,
        "Worker processes (0 = one per CPU this process may use); more than 4 per CPU, or more than the free memory "
        "holds, is refused.",
        min=0,
        max=512,
    )
    serial: bool = option(False, "Run one worker in this process (same code; for tests and debugging).")
    rollout: int = option(
        0,
        "Joint steps per rollout, gradients truncated at its ends (0: 50 as in the reference; 10 for --trainer "
        "batched).",
        min=0,
        max=1000,
    )
    gamma: float = option(0.99, "Discount factor.", min=0.0, max=1.0)
    gae_lambda: float = option(
        1.0, "GAE lambda (1.0 = plain n-step advantages, as Cordial Sync uses).", min=0.0, max=1.0
    )
    entropy_coef: float = option(0.01, "Weight of the entropy bonus.", min=0.0)
    value_coef: float = option(
        0.5, "Weight of the value loss 0.5*adv^2 (0.5 gives Cordial Sync's 0.25*adv^2).", min=0.0
    )
    lr: float = option(1e-4, "Adam learning rate.", min=0.0, max=1.0)
    grad_clip: float = option(3.0, "Clip gradients to this infinity norm (0 disables).", min=0.0)
    checkpoint_every: int = option(5000, "Write a checkpoint every this many episodes.", min=1)
    log_every: int = option(100, "Log train/* means every this many episodes.", min=1)
    val_every: int = option(
        1000, "Score the live model on validation episodes every this many episodes (0: never).", min=0
    )
    val_episodes: int = option(25, "Validation episodes per validation round.", min=1)
    val_scenes: str = option(
        "living-val", "Scenes of the validation episodes (a set or comma-separated names; fixed episode sets)."
    )
    trainer: str = option(
        "hogwild",
        "How the model is updated: hogwild (the paper's A3C: one process per worker, batch-1 updates) or batched "
        "(--envs environments in lockstep in this process, one forward per joint step, one update per rollout).",
        choices=("hogwild", "batched"),
    )
    envs: int = option(8, "Environments stepped in lockstep by --trainer batched (the batch of each forward; "
                       "with --distributed: per rank).",
                       min=1, max=4096)  # fmt: skip
    samplers: int = option(
        -1,
        "Processes that step --trainer batched's environments (0: the learner's own; -1: 0 below 8 CPUs, else one "
        "per CPU after two for the learner); the same numbers either way.",
        min=-1,
        max=4096,
    )
    threads: int = option(
        0,
        "torch threads of the --trainer batched learner (0: the CPUs the process may use, less one per sampler).",
        min=0,
        max=1024,
    )
    algo: str = option(
        "auto",
        "Update rule: a3c (the reference's), ppo (colman's, docs/train.md) or auto (ppo for --trainer batched, "
        "else a3c).",
        choices=("auto", "a3c", "ppo"),
    )
    ppo_epochs: int = option(2, "--algo ppo: passes over each rollout.", min=1, max=100)
    ppo_minibatches: int = option(
        0, "--algo ppo: steps per pass, each on a share of --envs (0: 4, at most --envs).", min=0
    )
    ppo_clip: float = option(0.2, "--algo ppo: clip range of the probability ratio.", min=0.0, max=10.0)
    device: str = option(
        "auto",
        "Where --trainer batched and --distributed run the model and optimiser: cuda, cpu, or auto (cuda when "
        "available, else cpu).",
        choices=("auto", "cpu", "cuda"),
    )
    amp: bool = option(
        False,
        "bfloat16 autocast of the policy forward in --trainer batched (losses in float32); on a CPU only with "
        "AMX or AVX512-BF16.",
    )
    distributed: bool = option(
        False,
        "Data-parallel training over torch.distributed ranks (torchrun or srun): the batched learner on --envs "
        "environments per rank, gradients summed over the ranks before each step (--trainer does not apply).",
    )
    problem: str = option(
        "furnlift",
        "What to train on: the FurnLift task, or a toy lifting task that tests the trainer in seconds.",
        choices=("furnlift", "toy"),
        cli_hidden=True,
    )

    def validate(self) -> None:
        self._resolve_trainer_defaults()
        try:
            resolve_scenes(self.val_scenes)
        except ConfigError as e:
            raise ConfigError(f"train.val_scenes (--val-scenes): {e}") from None
        # what the hogwild workers cannot do is refused, not ignored
        if self.trainer == "hogwild" and not self.distributed:
            if self.algo != "a3c":
                raise ConfigError("train.algo (--algo ppo) needs --trainer batched or --distributed: the hogwild "
                                  "workers run the reference's A3C; add --trainer batched or drop --algo")  # fmt: skip
            if self.amp:
                raise ConfigError("train.amp (--amp) needs --trainer batched or --distributed: the hogwild workers run "
                                  "float32 at batch 1 on the CPU; add --trainer batched or drop --amp")  # fmt: skip
            if self.device == "cuda":
                raise ConfigError("train.device (--device cuda) needs --trainer batched or --distributed: the hogwild "
                                  "workers run on the CPU; add --trainer batched or drop --device")  # fmt: skip
        if self.algo == "ppo" and self.ppo_minibatches > self.envs:
            raise ConfigError(f"train.ppo_minibatches (--ppo-minibatches {self.ppo_minibatches}) splits the "
                              f"--envs {self.envs} environments: use at most {self.envs}")  # fmt: skip

    def _resolve_trainer_defaults(self) -> None:
        """Replace the "trainer's default" values (rollout 0, algo auto, ppo_minibatches 0) by what they mean for
        this run's trainer, so that a recorded config says what ran. --trainer batched's default is the recipe
        that learned fastest per hour in bench/learn.py (docs/train.md); hogwild and --distributed keep the
        reference's A3C with 50-step rollouts."""
        batched = self.trainer == "batched" and not self.distributed
        derived: dict[str, object] = {}
        if self.algo == "auto":
            derived["algo"] = BATCHED_RECIPE["algo"] if batched else "a3c"
        if self.rollout == 0:
            derived["rollout"] = BATCHED_RECIPE["rollout"] if batched else 50
        if derived.get("algo", self.algo) == "ppo" and self.ppo_minibatches == 0:
            derived["ppo_minibatches"] = min(BATCHED_RECIPE["ppo_minibatches"], self.envs)
        if derived:
            self._derive(**derived)


@dataclass(frozen=True)
class DaggerConfig(ConfigBase):
    section = "dagger"

    warm_episodes: int = option(10_000, "Episodes over which the expert's action probability decays to 0.", min=0)
    expert_prob: float = option(
        0.9, "Probability of taking the expert's action at episode 0 (decays linearly).", min=0.0, max=1.0
    )
    imitation_coef: float = option(
        1.0, "Weight of the imitation loss -log P_joint(expert pair), on every step.", min=0.0
    )
    imitation_whole_run: bool = option(True, "Keep the imitation loss after the warm start (as Cordial Sync does).")
    a3c_on_expert_rollouts: bool = option(False, "Also apply the A3C loss to rollouts that contain expert steps.")
