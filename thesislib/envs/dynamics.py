"""Changed dynamics (Chapter 4, "Partially Observed Changes in Dynamics").

Every body mass and every dof damping is multiplied by one factor (as in the reference
code; inertias are left as they are); the thesis trains on {0.5, 1.5} and tests on
{1.0, 2.0}.
"""

from __future__ import annotations

TRAIN_SCALES = (0.5, 1.5)
TEST_SCALES = (1.0, 2.0)


def scale_dynamics(physics, factor: float) -> None:
    """Multiply ``body_mass`` and ``dof_damping`` of ``physics.model`` by ``factor`` in place."""
    if not factor > 0:
        raise ValueError(f"dynamics scale must be positive, got {factor}")
    physics.model.body_mass[:] *= factor
    physics.model.dof_damping[:] *= factor
