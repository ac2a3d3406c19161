"""Training (``colman train``): one loop, three update strategies, the pure maths they share, a toy test bed.

Where to start reading:

- the loop, once for every strategy: :mod:`colman.rl.loop` (``Trainer``: resume, checkpoints, validation,
  metrics, TensorBoard, progress, signals, the result); ``colman train`` calls it through
  :mod:`colman.rl.session` (open or resume the run), ``--distributed`` through :mod:`colman.rl.strategies.distributed.launch`
  (the launch: ranks, rendezvous, the process group);
- the update strategies, :mod:`colman.rl.strategies`: ``hogwild`` (the default, the paper's A3C: worker processes
  :mod:`~colman.rl.strategies.hogwild.pool` running :class:`~colman.rl.strategies.hogwild.worker.Worker`, the shared Adam :mod:`~colman.rl.strategies.hogwild.shared_optim`,
  the worker-count check :mod:`~colman.rl.strategies.hogwild.capacity`), ``batched`` (:mod:`colman.rl.strategies.batched.learner` and
  :mod:`colman.rl.strategies.batched.policy`: N environments in lockstep, on CPU or CUDA), ``distributed`` (the batched
  learner on every rank; the all-reduce and the ranks' ledgers in :mod:`colman.rl.strategies.distributed.sync`);
- the episode ledger and failure counts: :mod:`colman.rl.counters`;
- the pure maths: :mod:`colman.rl.maths.returns` (n-step and GAE), :mod:`colman.rl.maths.losses` (A3C, imitation),
  :mod:`colman.rl.maths.dagger` (the expert schedule and how its loss combines); the SYNC mixture maths, for FurnLift
  and the toy task alike, is :mod:`colman.policies.distributions`;
- the toy test bed: :mod:`colman.rl.problems` (what is trained on, by name), :mod:`colman.rl.problems.toy` (a two-agent
  lifting task that learns in seconds);
- FurnLift's side: :mod:`colman.rl.problems.furnlift_adapter` (the environment and policy adapters), :mod:`colman.rl.adapters`
  (the protocols the worker talks to), checkpoints (:mod:`colman.rl.checkpoint`), the one episode loop
  of validation and ``colman eval`` (:mod:`colman.rl.episode_loop`).
"""
