"""The controller stage: the AI2-THOR-shaped controller, its world state, actions, visibility queries and events."""
