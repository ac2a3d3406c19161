"""The batched strategy (``--trainer batched``): N environments in lockstep, one forward per joint step, one
update per rollout, on CPU or CUDA; its learner is every strategy's (hogwild: one environment per worker).

- :mod:`~colman.rl.strategies.batched.strategy`: the plug-in of the loop (device, ledger, the rollout loop);
- :mod:`~colman.rl.strategies.batched.learner`: one rollout of N environments and its update (start reading here);
- :mod:`~colman.rl.strategies.batched.appliers`: what the update does with the gradient (the learner's Adam;
  hogwild and distributed bring their own);
- :mod:`~colman.rl.strategies.batched.loss`: the rollout's loss, the sum of its segments' A3C + DAgger losses;
- :mod:`~colman.rl.strategies.batched.policy`: the model over N environments at once (device, frames, AMP);
- :mod:`~colman.rl.strategies.batched.samplers`: where the environments step (this process, or sampler processes).
"""
