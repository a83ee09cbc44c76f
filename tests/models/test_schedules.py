"""The iteration schedules of monsterpp.models.base (schedule) and monsterpp.models.rt (rt_schedule)."""

import pytest

from monsterpp.core.errors import InputError
from monsterpp.models.monster import schedule
from monsterpp.models.rt import rt_schedule


def test_schedules():
    assert schedule(32) == (25, 25)
    assert schedule(10) == (3, 3)
    assert schedule(7) == (0, 0)
    assert schedule(5) == (0, None)  # official: no alignment with fewer than 7 iterations
    assert rt_schedule(4) == (1, 1, 2) and rt_schedule(8) == (2, 2, 4)
    assert rt_schedule(4, test_mode=True) == (1, 1, 2)
    with pytest.warns(UserWarning, match="fixed"):
        assert rt_schedule(8, test_mode=True) == (1, 1, 2)
    with pytest.raises(InputError, match="iters >= 4"):
        rt_schedule(3)
