"""The independent side of tests/it/dynamics.rs: a clamped-free rod in PyElastica.

usage: pyelastica_rod.py PROGRAM ELEMENTS DT DURATION EVERY
  PROGRAM  sine:F:HZ       tip force F sin(2 pi HZ t) along z, from rest, straight
           release:F:T:C   tip force F along z held while settling T seconds with the
                           damping rate C (velocities then zeroed, the clock reset),
                           then removed at t = 0
           base:A:HZ:T:C   no tip force; the weight (9.81 m/s^2 along -z) and a base
                           translating along y, its position A sin(2 pi HZ t): in the
                           base's frame the uniform body force rho A (g - a(t)) on every
                           node, a(t) = -(2 pi HZ)^2 A sin(2 pi HZ t); settled T seconds
                           at the damping rate C under the weight alone first
Rod: L = 1 m, EI = 1 N m^2, rho A = 0.1 kg/m, radius 0.02 m (E and rho from them),
Poisson 0.5 (PyElastica's default), uniform damping DAMPING (1/s, env, default 1.1).
Prints "t x y z" of the tip every EVERY steps; with WRENCH=1 in the environment, each line
then also has "fx fy fz mx my mz": the wrench the rod puts on its clamp (lab frame, moment
about the base point), from the internal loads of the free part (below, `base_wrench`).

The clamp: rodshape's rod bends from the base point (a clamp region of half an element
between the held base frame and element 0). PyElastica's OneEndFixedBC holds element 0's
frame instead; the same clamp is built here from PyElastica's own parts: a first element
of length DELTA (1e-9 m) ending at the base point, both its nodes and its frame held, so
that PyElastica's first Voronoi region, of rest length (DELTA + h) / 2, is rodshape's.
"""

import os
import sys

import numpy as np
import elastica as ea


class Sim(ea.BaseSystemCollection, ea.Constraints, ea.Forcing, ea.Damping):
    pass


class TipForce(ea.NoForces):
    """A tip force along z whose amplitude the program sets: `force(t)`."""

    def __init__(self, program):
        super().__init__()
        self.program = program

    def apply_forces(self, system, time=np.float64(0.0)):
        system.external_forces[2, -1] += self.program.force(time)


class ApparentGravity(ea.NoForces):
    """The body force m (g - a(t)) on every node: the weight and a translating base's inertia."""

    def __init__(self, program):
        super().__init__()
        self.program = program

    def apply_forces(self, system, time=np.float64(0.0)):
        system.external_forces[:, :] += np.outer(self.program.apparent_gravity(time), system.mass)


class Damper(ea.DamperBase):
    """Uniform exact damping v <- exp(-c dt) v with a rate the program may change."""

    def __init__(self, program, time_step, **kwargs):
        super().__init__(**kwargs)
        self.program = program
        self.dt = time_step

    def dampen_rates(self, system, time):
        decay = np.exp(-self.program.damping * self.dt)
        system.velocity_collection *= decay
        system.omega_collection *= decay


def base_wrench(rod):
    """The wrench the rod puts on its clamp, from the internal loads of its free part.

    The clamp holds nodes 0 and 1 (the base point) and element 0's frame; the free part is
    nodes 2.. and elements 1... Its internal loads sum to the wrench the clamp puts on it
    (the internal force of element 1 at node 1 and the couple of Voronoi region 0 on
    element 1; every other internal load cancels in pairs), so the rod puts minus that on
    the clamp: the force -sum of `internal_forces` over the free nodes, and about the base
    point the moment -(sum of x_i x internal_forces_i + sum of the elements' internal
    torques turned to the lab frame). The torques also hold PyElastica's rotational
    transport terms, (J w / e) x w and the dilatation's: zero for a rod that bends in one
    plane (J w along w) and of the order of the rod's tiny stretch rate otherwise.
    """
    x = rod.position_collection[:, 2:] - rod.position_collection[:, 1:2]
    f = rod.internal_forces[:, 2:]
    q = rod.director_collection[:, :, 1:]
    torques = np.einsum("jik,jk->i", q, rod.internal_torques[:, 1:])
    force = -f.sum(axis=1)
    moment = -(np.cross(x, f, axis=0).sum(axis=1) + torques)
    return np.concatenate([force, moment])


class Program:
    def __init__(self, spec, damping):
        kind, *args = spec.split(":")
        self.kind = kind
        self.args = [float(a) for a in args]
        self.own_damping = damping
        self.damping = damping
        self.released = kind not in ("release", "base")

    def force(self, t):
        if self.kind == "sine":
            amplitude, hz = self.args
            return amplitude * np.sin(2.0 * np.pi * hz * t)
        if self.kind == "base":
            return 0.0
        return 0.0 if self.released else self.args[0]

    def apparent_gravity(self, t):
        if self.kind != "base":
            return np.zeros(3)
        amplitude, hz = self.args[0], self.args[1]
        omega = 2.0 * np.pi * hz
        a = -omega * omega * amplitude * np.sin(omega * t) if self.released else 0.0
        return np.array([0.0, -a, -9.81])


def main():
    spec, elements, dt, duration, every = sys.argv[1:6]
    elements, dt, duration, every = int(elements), float(dt), float(duration), int(every)
    damping = float(os.environ.get("DAMPING", "1.1"))
    length, ei, rho_a, radius = 1.0, 1.0, 0.1, 0.02
    area = np.pi * radius**2
    young = ei / (area * radius**2 / 4.0)
    density = rho_a / area
    sim = Sim()
    delta = 1e-9
    nodes = np.zeros((3, elements + 2))
    nodes[0, 0] = -delta
    nodes[0, 1:] = np.linspace(0.0, length, elements + 1)
    rod = ea.CosseratRod.straight_rod(
        elements + 1,
        np.array([-delta, 0.0, 0.0]),
        np.array([1.0, 0.0, 0.0]),
        np.array([0.0, 1.0, 0.0]),
        length + delta,
        radius,
        density,
        youngs_modulus=young,
        position=nodes,
    )
    sim.append(rod)
    sim.constrain(rod).using(ea.FixedConstraint, constrained_position_idx=(0, 1), constrained_director_idx=(0,))
    program = Program(spec, damping)
    sim.add_forcing_to(rod).using(TipForce, program)
    if program.kind == "base":
        sim.add_forcing_to(rod).using(ApparentGravity, program)
    sim.dampen(rod).using(Damper, program=program, time_step=dt)
    sim.finalize()
    stepper = ea.PositionVerlet()
    if program.kind in ("release", "base"):
        settle, rate = program.args[-2:]
        program.damping = rate
        t = 0.0
        for _ in range(int(round(settle / dt))):
            t = stepper.step(sim, t, dt)
        rod.velocity_collection[:] = 0.0
        rod.omega_collection[:] = 0.0
        program.damping = program.own_damping
        program.released = True
    out = sys.stdout
    wrench = os.environ.get("WRENCH") == "1"

    def line(t):
        tip = rod.position_collection[:, -1]
        text = f"{t:.9f} {tip[0]:.12e} {tip[1]:.12e} {tip[2]:.12e}"
        if wrench:
            text += "".join(f" {w:.12e}" for w in base_wrench(rod))
        out.write(text + "\n")

    t = 0.0
    steps = int(round(duration / dt))
    line(t)
    for k in range(1, steps + 1):
        t = stepper.step(sim, t, dt)
        if k % every == 0:
            line(k * dt)


if __name__ == "__main__":
    main()
