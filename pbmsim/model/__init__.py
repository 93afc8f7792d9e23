"""A validated scene compiled into what a run steps: ``build(scene)`` gives a ``Model`` (the
particle system with only the forces and walls the scene uses, the names of its rows, and the
timeline), after every check that needs the whole scene. The timeline's events change a copy of
the model's world as a run applies them; the model itself is never changed by a run."""
