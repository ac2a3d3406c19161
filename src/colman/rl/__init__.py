"""Training (``colman train``): one loop, three update strategies, the maths they share, what is trained on.

Start here; one line per part, each folder's ``__init__`` says what its files hold:

- the loop, at the top: ``session.py`` (``colman train`` and one rank of ``--distributed``: one run preparation,
  open or resume the run) -> ``loop.py`` (``Trainer``: resume, checkpoints, validation, metrics, TensorBoard,
  progress, signals) -> ``strategy.py`` (the contract between the loop and a strategy: ``Strategy`` and the
  ``Reporter`` the loop hands it), with what the loop owns beside it:
  ``counters.py`` (the episode ledger, seeds, ``EpisodeLog``), ``checkpoint.py``, ``progress.py``,
  ``episode_loop.py`` (the one episode loop of validation and ``colman eval``), ``adapters.py`` (what the loop
  and the strategies need from an environment and a policy), ``processes.py`` (what child processes share);
- ``strategies/``: how the model is updated, the loop's plug-ins, all three running the one learner of
  ``strategies/batched/learner.py`` with their own gradient applier: ``hogwild/`` (the default, the paper's A3C:
  the learner on one environment per worker process, its gradient pushed into the shared Adam), ``batched/``
  (``--trainer batched``: N environments in lockstep, CPU or CUDA), ``distributed/`` (``--distributed``: the
  learner on every torch.distributed rank, gradients summed over the ranks, and its launch);
- ``maths/``: returns and GAE, the A3C and imitation losses, the DAgger schedule, the gradient clip (no
  processes, no environments; the SYNC mixture maths are :mod:`colman.policies.distributions`);
- ``problems/``: what is trained on, by name: FurnLift (``furnlift_adapter.py``) or the toy test bed
  (``toy.py``: a two-agent lifting task that learns in seconds).
"""
