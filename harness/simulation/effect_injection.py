"""The MuJoCo model of a scene with its structural and integrator effects.

Kept here, not in :mod:`harness.effects`, so the effects package never imports the
simulation (the simulation imports the effects: one direction only).
"""

from __future__ import annotations

from collections.abc import Sequence

from harness.effects import Effect, apply_to_mjcf, integrator_override


def effect_model(scene, effects: Sequence[Effect], *, dt: float, substeps: int,
                 integrator: str = "RK4", output_quantity: str = "displacement"):
    """(compiled ``mujoco.MjModel``, sub-steps per sample) of ``scene`` with ``effects``.

    An integrator effect (``implicit_integrator``) replaces ``integrator`` and ``substeps``;
    structural effects edit the joints of their DOFs (:func:`harness.effects.apply_to_mjcf`).
    """
    import mujoco

    over = integrator_override(effects)
    if over is not None:
        integrator, substeps = over
    xml = scene.mjcf(timestep=dt / substeps, integrator=integrator,
                     output_quantity=output_quantity)
    return mujoco.MjModel.from_xml_string(apply_to_mjcf(xml, scene, effects)), substeps


__all__ = ["effect_model"]
