"""The distributed strategy (``colman train --distributed``): the batched learner on every torch.distributed rank,
gradients summed over the ranks before each optimiser step.

- :mod:`~colman.rl.strategies.distributed.launch`: the launch (torchrun or srun, the process group), the entry of
  ``colman train --distributed`` (start reading here);
- :mod:`~colman.rl.strategies.distributed.strategy`: the plug-in of the loop on each rank;
- :mod:`~colman.rl.strategies.distributed.sync`: the gradient all-reduce and the ranks' episode ledgers.
"""
