"""The task's rules over arrays, each defined once: edge errors and the other predicates,
rewards, observations and the episode metrics (the task layer, ``escort_env.task``, applies
them to a world)."""
