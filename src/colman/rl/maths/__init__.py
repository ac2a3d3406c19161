"""The maths of training: functions of tensors and configs, no processes, environments or state of their own.

- :mod:`~colman.rl.maths.returns`: n-step discounted returns and GAE;
- :mod:`~colman.rl.maths.losses`: the A3C actor-critic loss's terms, PPO's surrogate, the imitation log-probabilities;
- :mod:`~colman.rl.maths.dagger`: the expert schedule (DAgger warm start) and when each loss applies;
- :mod:`~colman.rl.maths.gradients`: the gradients' inf-norm clip of every update.

Nothing here imports the loop, the strategies, the problems, a process pool or the simulator (a contract of
``make lint``); the SYNC mixture maths are :mod:`colman.policies.distributions`.
"""
