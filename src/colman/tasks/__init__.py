"""The FurnLift task: scene sets, rules, episodes, the shortest-path expert and the PettingZoo environment.

Import what you need from the submodules (``colman.tasks.env.make_env`` ...); this package module stays light so
that configs can check scene names without importing the simulator or PettingZoo.
"""
