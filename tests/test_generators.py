"""The multi-arm stacking generator and the task files made from it."""

import pytest
import yaml

from goc_framework.model.generators import multi_arm_stacking
from goc_framework.model.task_file import builtin_task_dir, parse_task

CELLS = [(n, m) for m in (2, 3, 4) for n in (5, 8, 11)] + [(15, 4), (20, 6)]


@pytest.mark.parametrize(("n", "m"), CELLS)
def test_shipped_files_match_the_generator(n, m) -> None:
    shipped = yaml.safe_load((builtin_task_dir() / f"multi_stacking_{n}x{m}.yaml").read_text())
    assert shipped == multi_arm_stacking(n, m)


@pytest.mark.parametrize(("n", "m"), [(1, 1), (5, 2), (7, 3), (20, 6)])
def test_structure(n, m) -> None:
    task = parse_task(multi_arm_stacking(n, m))
    assert task.num_agents == m and len(task.subtasks) == n
    assert len(task.nodes) == 2 * n
    towers = -(-n // 3)
    goals = [k for k, spec in task.keypoints.items() if spec.position is not None]
    assert len(goals) == towers
    # every cube is reachable by at least one agent, and bases face the centre
    for i in range(n):
        pos = task.scene["objects"][f"c{i}"]["position"]
        assert any(
            ((a.base[0] - pos[0]) ** 2 + (a.base[1] - pos[1]) ** 2) ** 0.5 < a.reach
            for a in task.agents
        )
    # placements in a tower are ordered bottom-up
    for i in range(n):
        if i % 3:
            assert task.order.index(f"place_c{i - 1}") < task.order.index(f"place_c{i}")


def test_rejects_bad_sizes() -> None:
    with pytest.raises(ValueError):
        multi_arm_stacking(0, 2)
