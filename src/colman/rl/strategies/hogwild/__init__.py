"""The hogwild strategy (``--trainer hogwild``, the default): the paper's A3C, as Cordial Sync's code runs it.

- :mod:`~colman.rl.strategies.hogwild.strategy`: the plug-in of the loop (start the pool, relay its episodes);
- :mod:`~colman.rl.strategies.hogwild.pool`: the worker (the batched learner on one environment, episodic
  rollouts; start reading here) and the worker and validation processes' entry points;
- :mod:`~colman.rl.strategies.hogwild.shared_optim`: the Adam whose state all workers share, and the applier that
  pushes a worker's gradient into it;
- :mod:`~colman.rl.strategies.hogwild.capacity`: the worker count this machine can run.
"""
