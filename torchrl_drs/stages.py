"""Stage indicators: monotone closure, stage index and the transform that adds them.

A task family with ``K`` stages designs ``K - 1`` boolean indicators of the next
state; the task's success signal is the ``K``-th. The indicators are made
monotone (an indicator that holds implies every earlier one) and the stage of a
state is the number of indicators that hold, an integer in ``0..K``
(docs/method.md §1).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey
from torchrl.data.tensor_specs import Bounded, Composite, TensorSpec, Unbounded
from torchrl.envs.transforms import Transform

__all__ = ["monotone_indicators", "stage_index", "StageIndicatorTransform"]

Indicator = Callable[[TensorDictBase], torch.Tensor] | NestedKey


def monotone_indicators(indicators: torch.Tensor) -> torch.Tensor:
    """Closes a stack of stage indicators so that a later one implies every earlier one.

    Equivalent to ``ind[j - 1] |= ind[j]`` applied from the last indicator to the
    first, computed as a reversed cumulative "or" over the last dimension.

    Args:
        indicators (torch.Tensor): indicators of shape ``[..., K]`` (bool, or numbers
            read as ``!= 0``); the last one is the task's success.

    Returns:
        A bool tensor of the same shape.

    Examples:
        >>> import torch
        >>> monotone_indicators(torch.tensor([[False, True, False], [True, False, False]]))
        tensor([[ True,  True, False],
                [ True, False, False]])
    """
    ind = indicators.bool() if indicators.dtype != torch.bool else indicators
    # flip -> running "or" (cummax over 0/1) -> flip back.
    return ind.flip(-1).to(torch.uint8).cummax(-1).values.flip(-1).bool()


def stage_index(indicators: torch.Tensor) -> torch.Tensor:
    """Returns the stage (the number of indicators that hold after monotone closure).

    Args:
        indicators (torch.Tensor): indicators of shape ``[..., K]``, success last.

    Returns:
        An int64 tensor of shape ``[...]`` with values in ``0..K``.

    Examples:
        >>> import torch
        >>> stage_index(torch.tensor([[False, False], [False, True], [True, False]]))
        tensor([0, 2, 1])
    """
    return monotone_indicators(indicators).sum(-1)


class StageIndicatorTransform(Transform):
    """Computes the stage of every state and appends the indicators to the observation.

    For every step (and every reset) the transform evaluates the ``K - 1``
    designed indicators and the success signal on the (next) tensordict, makes
    them monotone (:func:`monotone_indicators`), writes the stage index under
    ``stage_key`` (int64, shape ``[*batch, 1]``, values ``0..K``) and appends the
    ``K - 1`` designed indicators as 0/1 floats to the observation, so that the
    policy and the discriminator both see them. Specs are updated accordingly.

    Args:
        indicators (dict[str, callable or NestedKey]): the designed indicators, in
            stage order. A value is either a key of the env's output (for instance an
            info entry such as ``"is_grasped"``) or a callable
            ``fn(tensordict) -> Tensor`` evaluated on the step's output. Values may be
            bool or numeric (``!= 0`` holds) with shape ``[*batch]`` or ``[*batch, 1]``.
            May be empty (the one-stage variant, ``K = 1``).
        success_key (NestedKey): key of the success signal. Defaults to ``"success"``.
        observation_key (NestedKey): key of the observation to extend. Defaults to
            ``"observation"``.
        stage_key (NestedKey): key the stage index is written to. Defaults to ``"stage"``.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> t = StageIndicatorTransform({"grasped": "is_grasped"})
        >>> td = TensorDict(
        ...     observation=torch.zeros(3, 4),
        ...     is_grasped=torch.tensor([False, True, False]),
        ...     success=torch.tensor([False, False, True]),
        ...     batch_size=[3],
        ... )
        >>> out = t(td)
        >>> out["stage"].squeeze(-1)
        tensor([0, 1, 2])
        >>> out["observation"][:, -1]  # "grasped", closed by success in the last row
        tensor([0., 1., 1.])
    """

    def __init__(
        self,
        indicators: Mapping[str, Indicator],
        success_key: NestedKey = "success",
        observation_key: NestedKey = "observation",
        stage_key: NestedKey = "stage",
    ) -> None:
        if not isinstance(indicators, Mapping):
            raise TypeError(
                "StageIndicatorTransform: `indicators` must be a dict {name: key or callable} "
                f"in stage order, got {type(indicators).__name__}."
            )
        for name, ind in indicators.items():
            if not (callable(ind) or isinstance(ind, (str, tuple))):
                raise TypeError(
                    f"StageIndicatorTransform: indicator {name!r} must be a tensordict key "
                    f"or a callable(tensordict) -> Tensor, got {type(ind).__name__}."
                )
        key_inputs = [ind for ind in indicators.values() if not callable(ind)]
        super().__init__(
            in_keys=[observation_key, *key_inputs, success_key],
            out_keys=[observation_key, stage_key],
        )
        self.indicators = dict(indicators)
        self.indicator_names: list[str] = list(indicators)
        self.success_key = success_key
        self.observation_key = observation_key
        self.stage_key = stage_key

    @property
    def n_stages(self) -> int:
        """The number of stages ``K`` (designed indicators + success)."""
        return len(self.indicators) + 1

    def _read(self, td: TensorDictBase, name: str, ind: Indicator) -> torch.Tensor:
        value = ind(td) if callable(ind) else td.get(ind, None)
        if value is None:
            raise KeyError(
                f"StageIndicatorTransform: indicator {name!r} reads key {ind!r}, which is "
                f"not in the env output (keys: {sorted(map(str, td.keys(True, True)))}). "
                "Pass an existing key or a callable."
            )
        value = torch.as_tensor(value, device=td.device)
        batch = td.batch_size
        if value.shape == (*batch, 1):
            value = value.squeeze(-1)
        if value.shape != batch:
            raise ValueError(
                f"StageIndicatorTransform: indicator {name!r} has shape {tuple(value.shape)}; "
                f"expected the batch shape {tuple(batch)} (or {(*batch, 1)})."
            )
        return value.bool() if value.dtype != torch.bool else value

    def indicators_of(self, td: TensorDictBase) -> torch.Tensor:
        """Returns the monotone indicators ``[*batch, K]`` (success last) of a step's output.

        Examples:
            >>> import torch
            >>> from tensordict import TensorDict
            >>> t = StageIndicatorTransform({"near": lambda td: td["dist"] < 0.1})
            >>> td = TensorDict(dist=torch.tensor([0.5, 0.0]), success=torch.tensor([True, False]), batch_size=[2])
            >>> t.indicators_of(td)
            tensor([[ True,  True],
                    [ True, False]])
        """
        columns = [self._read(td, name, ind) for name, ind in self.indicators.items()]
        columns.append(self._read(td, "success", self.success_key))
        return monotone_indicators(torch.stack(columns, -1))

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        ind = self.indicators_of(next_tensordict)
        obs = next_tensordict.get(self.observation_key)
        designed = ind[..., :-1].to(obs.dtype if obs.is_floating_point() else torch.float32)
        next_tensordict.set(self.observation_key, torch.cat([obs.to(designed.dtype), designed], -1))
        next_tensordict.set(self.stage_key, ind.sum(-1, keepdim=True))
        return next_tensordict

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        return self._call(tensordict)

    def _reset(
        self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase
    ) -> TensorDictBase:
        return self._call(tensordict_reset)

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        spec = observation_spec[self.observation_key]
        extra = self.n_stages - 1
        shape = (*spec.shape[:-1], spec.shape[-1] + extra)
        dtype = spec.dtype if spec.dtype.is_floating_point else torch.float32
        new_spec: TensorSpec
        if isinstance(spec, Bounded):
            low = torch.cat(
                [
                    spec.space.low.to(dtype),
                    spec.space.low.new_zeros(spec.shape[:-1] + (extra,)).to(dtype),
                ],
                -1,
            )
            high = torch.cat(
                [
                    spec.space.high.to(dtype),
                    spec.space.high.new_ones(spec.shape[:-1] + (extra,)).to(dtype),
                ],
                -1,
            )
            new_spec = Bounded(low=low, high=high, shape=shape, dtype=dtype, device=spec.device)
        else:
            new_spec = Unbounded(shape=shape, dtype=dtype, device=spec.device)
        observation_spec[self.observation_key] = new_spec
        observation_spec[self.stage_key] = Bounded(
            low=0,
            high=self.n_stages,
            shape=(*observation_spec.shape, 1),
            dtype=torch.int64,
            device=spec.device,
        )
        return observation_spec

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}(indicators={self.indicator_names}, "
            f"success_key={self.success_key!r}, n_stages={self.n_stages})"
        )
