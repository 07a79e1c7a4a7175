"""What the wrappers that change both the observation and the info share
(:class:`ObsInfoWrapper`): ``reset`` and ``step`` that pass the wrapped environment's returns
through one ``_apply``."""

from __future__ import annotations

from typing import Any


class ObsInfoWrapper:
    """A mixin, before ``gymnasium.Wrapper`` or ``gymnasium.vector.VectorWrapper`` in the
    bases: ``reset`` and ``step`` hand the wrapped environment's observation and info to
    :meth:`_apply` (after :meth:`_on_reset` on a reset) and return what it makes of them;
    rewards and episode ends pass unchanged."""

    env: Any

    def _apply(self, obs: Any, info: dict) -> tuple[Any, dict]:
        """The observation and info this wrapper hands on: each wrapper defines its own."""
        raise NotImplementedError(f"{type(self).__name__} must define _apply(obs, info)")

    def _on_reset(self) -> None:
        """Called after the wrapped environment's reset, before :meth:`_apply`."""

    def reset(self, *, seed: Any = None, options: dict | None = None):
        obs, info = self.env.reset(seed=seed, options=options)
        self._on_reset()
        return self._apply(obs, info)

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        obs, info = self._apply(obs, info)
        return obs, reward, terminated, truncated, info
