"""Head early stop: freeze a head once the agent reliably gets past its stage."""

from __future__ import annotations

from typing import Any

import torch

from torchrl_drs.modules import StageDiscriminator

__all__ = ["HeadEarlyStop"]


class HeadEarlyStop:
    """Decides which discriminator heads are done training (docs/method.md §3, ``disc_th``).

    Fed with the highest stage of each finished training episode
    (:meth:`~torchrl_drs.StageBuffers.extend` returns them). At the end of each
    logging window, head ``k`` is marked done for good when the fraction of the
    window's episodes that reached stage ``k + 1`` or higher is greater than
    ``threshold``; for the last head this is the success rate. A window with fewer
    than ``min_episodes`` episodes is not judged: its counts carry over to the next
    window, so that a handful of lucky episodes cannot freeze a head.

    Args:
        n_stages (int): ``K``.
        threshold (float): ``disc_th``. Defaults to ``0.95``.
        min_episodes (int): the fewest episodes a window needs to be judged.
            Defaults to ``20``.

    Examples:
        >>> import torch
        >>> stop = HeadEarlyStop(n_stages=2, threshold=0.95, min_episodes=4)
        >>> stop.update(torch.tensor([1, 1, 2, 1]))   # every episode passed stage 0
        >>> stop.end_window()
        tensor([ True, False])
        >>> stop.reach_rates  # of the window just judged
        tensor([1.0000, 0.2500])
    """

    def __init__(self, n_stages: int, threshold: float = 0.95, min_episodes: int = 20) -> None:
        if not 0.0 <= threshold <= 1.0:
            raise ValueError(f"HeadEarlyStop: threshold must be in [0, 1], got {threshold}.")
        if min_episodes < 1:
            raise ValueError(f"HeadEarlyStop: min_episodes must be >= 1, got {min_episodes}.")
        self.n_stages = n_stages
        self.threshold = threshold
        self.min_episodes = min_episodes
        self.done = torch.zeros(n_stages, dtype=torch.bool)
        self.reach_rates = torch.full((n_stages,), float("nan"))
        self._reached = torch.zeros(n_stages, dtype=torch.long)
        self._episodes = 0

    def update(self, highest_stages: torch.Tensor) -> None:
        """Counts finished episodes by their highest stage (int, ``0..K``)."""
        s = highest_stages.reshape(-1).long().cpu()
        if s.numel() == 0:
            return
        levels = torch.arange(1, self.n_stages + 1)
        self._reached += (s[:, None] >= levels).sum(0)
        self._episodes += int(s.numel())

    def end_window(self) -> torch.Tensor:
        """Judges the window (if it holds ``min_episodes``) and returns the done mask ``[K]``."""
        if self._episodes >= self.min_episodes:
            self.reach_rates = self._reached.double().div(self._episodes).float()
            self.done |= self.reach_rates > self.threshold
            self._reached.zero_()
            self._episodes = 0
        return self.done.clone()

    def apply(self, discriminator: StageDiscriminator) -> None:
        """Marks the done heads on the discriminator, those that have trained only.

        ``discriminator.done |= self.done & discriminator.trained``: a head whose stage
        agents pass before it ever took a step (no failure data yet) stays open, so it
        trains once data arrives and is frozen at the next window after that; freezing
        it untrained would leave its reward term at 0 for good.

        Examples:
            >>> stop = HeadEarlyStop(1, min_episodes=1)
            >>> stop.update(torch.tensor([1])); _ = stop.end_window()
            >>> disc = StageDiscriminator(2, 1); stop.apply(disc); disc.done
            tensor([False])
            >>> _ = disc.mark_trained(torch.tensor([True])); stop.apply(disc); disc.done
            tensor([True])
        """
        done = self.done.to(discriminator.done.device)
        discriminator.done |= done & discriminator.trained

    def state_dict(self) -> dict[str, Any]:
        """Window counts and the done mask."""
        return {
            "done": self.done.clone(),
            "reach_rates": self.reach_rates.clone(),
            "reached": self._reached.clone(),
            "episodes": self._episodes,
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restores :meth:`state_dict`."""
        # CPU-side counters, whatever map_location the checkpoint was restored with
        self.done = state["done"].to("cpu", copy=True)
        self.reach_rates = state["reach_rates"].to("cpu", copy=True)
        self._reached = state["reached"].to("cpu", copy=True)
        self._episodes = int(state["episodes"])
