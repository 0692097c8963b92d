"""A node that works a while before its first step (loaded with KAGURA_PLUGINS)."""
import time

from kagura.runner import node, progress


@node("hostile.slow_start", output="value")
def slow_start(a: float, *, first_step_s: float = 1.0, steps: int = 2) -> float:
    """Report `steps` steps, the first after `first_step_s` seconds (a long first epoch)."""
    bar = progress.callback("epochs", steps)
    for i in range(steps):
        time.sleep(first_step_s if i == 0 else 0.0)
        bar(i + 1)
    return a
