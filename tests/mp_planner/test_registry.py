from __future__ import annotations

import pytest

from mp_planner.registry import Registry


def test_register_make_and_errors():
    reg: Registry[object] = Registry("widget")

    @reg.register("a")
    class A:
        def __init__(self, size: int = 1) -> None:
            self.size = size

    assert A.name == "a" and "a" in reg and list(reg) == ["a"]
    assert reg.make("a", size=3).size == 3
    reg.register("a")(A)  # registering the same factory again is harmless
    with pytest.raises(ValueError, match="already registered"):
        reg.register("a")(lambda: None)
    with pytest.raises(ValueError, match=r"unknown widget 'b'; choose one of a"):
        reg.make("b")
