"""The simulator: named layouts, the packer, the servo period and its hosts, the engines, results.

The servo is one thing however it is hosted.  :func:`sgcmg.sim.kernel.servo_period`
advances one unit by one speed sample (inputs held, divergence checks, speed loop,
``speed_div`` ticks of current loop and plant, saved samples); :func:`~sgcmg.sim.kernel.run_case`
(a run, a batch, the co-simulation :class:`~sgcmg.sim.stepper.Stepper` and the FMU on it) and
:func:`~sgcmg.sim.array_kernel.unit_period` (a unit of an array) call it, and nothing
else calls the speed loop, the current loop or the plant's tick.  The plant's
mechanics are :func:`sgcmg.sim.plant.drive_accelerations`, for the right-hand side and
for the array's reaction torques alike, and one RK4, :func:`sgcmg.sim.integrators.rk4_scheme`,
steps the plant and the spacecraft body.

What a change must provide, site by site (``tests/test_sim_contract.py`` fails when
one is missed):

Adding a plant state
    1. ``layout.State``: the field, with its unit; ``NX``, ``STATE`` and ``STATE_NAMES``
       follow from it, and with them the rows of ``X`` (runs, arrays), the stepper's and
       the FMU's saved state and the divergence report (``failure``).
    2. ``plant.plant_rates``: its rate, in every ``State`` it returns (geared, direct, locked).
    3. ``plant.state_is_finite``: the field in the divergence check.
    4. ``plant.load_state`` and ``plant.store_state``: the row ↔ ``State`` (the only
       code that indexes a state row by number).
    5. ``integrators``: ``_axpy``, ``_rk4_sum`` and ``heun_step``, field by field.
    6. ``pack.initial_state``: its value at t = 0.
    7. A saved signal of the same name (below), so that runs, arrays and the FMU show it.
    8. The native port ``fmu/native/sgcmg_servo.c``: its rate in ``plant_rhs`` (its index macro
       comes with the generated header, :func:`sgcmg.fmu.cgen.layout_header`);
       ``tests/test_native_conformance.py`` fails until the C matches.

Adding a signal
    1. ``layout.Signals``: the field (SI).
    2. ``kernel.save_sample``: the value written, from the state, the controller and ``q``.
    3. ``fmu.variables._OUTPUTS``: its unit and description (``output_variables`` refuses
       a signal without one).
    4. An array run shows a servo signal only when ``array_layout.ServoColumns`` and
       ``array_kernel._save_row`` name it.
    5. The native port's ``save_sample`` (``fmu/native/sgcmg_servo.c``) writes it too.

Adding a host of the servo period (a Basilisk module, another kernel)
    1. Hold the unit's packed tuple (``kernel.packed``, or ``array_kernel.packed_row``
       for a row of a table), its plant state (``plant.load_state``), its controller row
       ``c`` and the cogging reference carried in ``c``.
    2. Call ``kernel.servo_period`` once per speed sample (or for the ticks up to the next
       one: an inlined block, so the call costs nothing and the period compiles once for
       every host); never restate its sequence (the C port, ``fmu/native/sgcmg_servo.c``, is the one
       other statement of it, pinned to this one by ``tests/test_native_conformance.py``).
       Advance ``c[CTRL.tick]`` and write the state and reference back (``plant.store_state``)
       only when it returns ``ok``.
    3. On a stop, report the status row it wrote (code, tick of the stop, tick of the
       state returned) with ``failure.failure_message`` or ``failure.stop_description``;
       the state it returns is the last finite one.
"""
