"""Physical constants shared by the controller and the simulated plant (SI units)."""

#: Specific gas constant of dry air, J/(kg K). The paper calls R "the universal gas
#: constant"; eq. 14 is only dimensionally right with the specific constant of air.
R_AIR_J_KG_K = 287.05
#: Air temperature assumed by the force law, K (20 degC).
T_AIR_K = 293.15
#: Ratio of specific heats of air (adiabatic exponent) used in eqs. 14, 16, 17, 18.
K_AIR = 1.4
#: Standard atmosphere, Pa absolute.
P_ATM_PA = 101_325.0
#: Supply pressure of the paper (section 3.4), Pa gauge.
P_SUPPLY_GAUGE_PA = 690_000.0
#: Supply pressure, Pa absolute.
P_SUPPLY_PA = P_SUPPLY_GAUGE_PA + P_ATM_PA
#: Standard gravity, m/s^2 (acts along -z of the task frame).
G_M_S2 = 9.80665
#: Inches to metres (Appendix B is written in inches).
IN_TO_M = 0.0254
#: Centre voltage of the Festo MPYE servovalve: no flow, V.
U_CENTRE_V = 5.0
#: Command range of the servovalve, V.
U_MIN_V = 0.0
U_MAX_V = 10.0
#: Standard-litre per minute of air (ISO 6358 reference: 20 degC, 1 atm), kg/s per SLPM.
#: rho0 = 1.185 kg/m^3 (physics notes); 1 SLPM = 1e-3 m^3 / 60 s.
KG_S_PER_SLPM = 1.185e-3 / 60.0
#: Speed of sound in air at 20 degC, m/s: a tube of length L delays flow by L / c.
SPEED_OF_SOUND_M_S = 343.0
#: Servovalve spool: natural frequency and damping the controller assumes for the
#: Festo MPYE (physics notes: "second order, about 100 Hz, damping about 0.7 (?)").
SPOOL_NATURAL_HZ = 100.0
SPOOL_DAMPING = 0.7
