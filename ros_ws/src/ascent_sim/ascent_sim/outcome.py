"""The truth of a flight for checking the prognosis: whether it reached the target orbit,
when the engine stopped, the delta-v margin (the definition of
:func:`ascent_model.vehicle.delta_v_margin`) and the orbit it ended in."""
from __future__ import annotations

from ascent_model import faults, vehicle
from ascent_sim.simulator import GAMMA, H, MASS, V, FlightData
from ivhm_common import bus

#: Mass (slug) above the burnout mass that still counts as propellant left: the simulator
#: locates depletion to the last bits of the step.
DEPLETED_SLUG = 1e-6


def flight_outcome(flight: FlightData,
                   target: vehicle.TargetOrbit = vehicle.TargetOrbit()) -> dict | None:
    """summary.json ``outcome``; None when the flight ended before cut-off or propellant
    depletion (a duration cut it short)."""
    if flight.cutoff_time_s is None:
        return None
    y = flight.final_state
    reached = bool(y[MASS] - vehicle.STAGE_2.burnout_mass_slug > DEPLETED_SLUG)
    thrust_loss = flight.scenario.fault_vector(flight.cutoff_time_s)[
        bus.FAULTS.index(bus.THRUST_LOSS)]
    perigee, apogee = flight.final_orbit_nmi
    return {
        'reached_orbit': reached,
        'cutoff_time_s': float(flight.cutoff_time_s),
        'delta_v_margin_ft_s': float(vehicle.delta_v_margin(
            reached, y[MASS], y[H], y[V], faults.faulty_thrust(1.0, thrust_loss),
            target.specific_energy)),
        'perigee_nmi': float(perigee), 'apogee_nmi': float(apogee),
    }
