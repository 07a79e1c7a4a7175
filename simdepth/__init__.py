"""simdepth's base: the command line, the errors it turns into messages, file writing and
reading shared by every job, and the options built from config dataclasses.

Nothing here imports torch, MuJoCo or Gymnasium: ``depth/``, ``envs/`` and ``agents/`` build on
this package, never the other way round.
"""
