"""The single-instance views of the batched classes (issue 14).

Every layer's arithmetic lives in a batched class whose state has a leading axis of N
slots (``FlightBatch``, ``ImuBatch``, ``FilterBatch``, ...).  Its single-instance
counterpart (``Flight``, ``Imu``, ``TransferAlignmentFilter``, ...) is the N = 1 case: it
holds a one-slot batch in ``self.batch`` and delegates.  :class:`SingleView` gives each of
them the one way to wrap an existing one-slot batch without copying or resetting it.
"""

from __future__ import annotations

from typing import Any, ClassVar, TypeVar

from alignenv.errors import require

V = TypeVar("V", bound="SingleView")


class SingleView:
    """Mixin of the N = 1 classes.  Subclasses set :attr:`_BATCH` (the batched class) and
    may extend :meth:`_attach` (what the view keeps of its batch besides ``self.batch``)."""

    _BATCH: ClassVar[type]

    def _attach(self, batch: Any) -> None:
        self.batch = batch

    @classmethod
    def of_batch(cls: type[V], batch: Any) -> V:
        """The single-instance view of a one-slot *batch*: it shares the batch's state (no
        copy, no reset)."""
        n = getattr(batch, "n_slots", getattr(batch, "n", None))
        require(isinstance(batch, cls._BATCH) and n == 1, "batch", batch,
                f"a {cls._BATCH.__name__} with n = 1")
        view = cls.__new__(cls)
        view._attach(batch)
        return view
