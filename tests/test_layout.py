"""Lattice arrays at staggered page offsets (bandsweep.engine.layout): where they lie, not what."""

import numpy as np

from bandsweep.engine import layout as _layout
from bandsweep.engine.params import Params
from bandsweep.engine.state import initial_state
from bandsweep.engine.workspace import Workspace


def test_each_slot_starts_at_its_own_offset_within_a_page():
    for slot in range(12):
        a = _layout.staggered((3, 5, 7), slot, fill=2.5)
        assert a.shape == (3, 5, 7) and a.flags.c_contiguous and a.dtype == np.float64
        assert (a == 2.5).all()
        expected = (_layout.FIRST_BYTES + slot * _layout.SLOT_BYTES) % _layout.PAGE
        assert a.ctypes.data % _layout.PAGE == expected
    flags = _layout.staggered((4,), 0, dtype=np.uint8, fill=1)
    assert flags.dtype == np.uint8 and (flags == 1).all()


def test_the_state_and_workspace_arrays_do_not_share_a_page_offset():
    params = Params(nx=16, ny=16)
    state = initial_state(params)
    work = Workspace.for_state(state, params)
    arrays = [state.force, state.psi, state.rate, work.spare, work.flux, work.limiter,
              work.moved, work.bond_x, work.bond_y, work.psi_next]  # fmt: skip
    offsets = [a.ctypes.data % _layout.PAGE for a in arrays]
    assert len(set(offsets)) == len(offsets)
