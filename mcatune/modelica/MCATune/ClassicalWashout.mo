within MCATune;
model ClassicalWashout "Classical (Reid-Nahon) washout of Casas et al. 2016, Fig. 1 and section 2.1"
  // Signal flow (axes of docs/conventions.md; every top-level numeric parameter is a tuning gene,
  // except tilt_track_T, a numerical constant of the event-free rate limiter):
  //   translational: f -> TA -> TX (R(commanded roll, pitch, yaw), minus gravity) -> THPF -> 1/s^2
  //   rotational:    w -> RA -> RX (Euler rates at the commanded roll, pitch) -> RHPF -> 1/s
  //   tilt:          TA f_x, f_y (body) -> LPF -> TC (roll = -asin(f_x/g), pitch = +asin(f_y/g),
  //                  scaled, limited) -> RL -> added to roll and pitch
  // Because TX uses the commanded attitude (all states, so no algebraic loop), the
  // translational channel only receives the part of the scaled force the tilt does not
  // already deliver through gravity: to first order a_in_x = s_x f_x + g roll and
  // a_in_y = s_y f_y - g pitch.
  // Suffixes: translational and tilt parameters name the specific-force axis (_x: f_x, sway,
  // roll tilt; _y: f_y, surge, pitch tilt); rotational parameters name the rotation axis
  // (_x: about X = pitch, _y: about Y = roll, _z: about Z = yaw).

  // TA: translational scaling of the specific force (z: of its deviation from 1 g)
  parameter Real ta_scale_x(min = 0, max = 1, unit = "1") = 0.5
    "TA translational scale factor, X (sway)";
  parameter Real ta_scale_y(min = 0, max = 1, unit = "1") = 0.5
    "TA translational scale factor, Y (surge)";
  parameter Real ta_scale_z(min = 0, max = 1, unit = "1") = 0.5
    "TA translational scale factor, Z (heave)";
  // RA: rotational scaling of the angular velocity
  parameter Real ra_scale_x(min = 0, max = 1, unit = "1") = 0.5
    "RA angular scale factor, about X (pitch)";
  parameter Real ra_scale_y(min = 0, max = 1, unit = "1") = 0.5
    "RA angular scale factor, about Y (roll)";
  parameter Real ra_scale_z(min = 0, max = 1, unit = "1") = 0.5
    "RA angular scale factor, about Z (yaw)";
  // THPF: translational high-pass k s^3/((s + wb)(s^2 + 2 zeta wn s + wn^2)), inertial frame
  parameter Real thpf_wn_x(min = 0, max = 10, unit = "rad/s") = 2.0
    "THPF break frequency, X (sway)";
  parameter Real thpf_wn_y(min = 0, max = 10, unit = "rad/s") = 2.0
    "THPF break frequency, Y (surge)";
  parameter Real thpf_wn_z(min = 0, max = 10, unit = "rad/s") = 2.5
    "THPF break frequency, Z (heave)";
  parameter Real thpf_gain_x(min = 0, max = 1, unit = "1") = 1.0
    "THPF gain, X (sway)";
  parameter Real thpf_gain_y(min = 0, max = 1, unit = "1") = 1.0
    "THPF gain, Y (surge)";
  parameter Real thpf_gain_z(min = 0, max = 1, unit = "1") = 1.0
    "THPF gain, Z (heave)";
  parameter Real thpf_zeta_x(min = 0.1, max = 2, unit = "1") = 1.0
    "THPF damping ratio, X (sway)";
  parameter Real thpf_zeta_y(min = 0.1, max = 2, unit = "1") = 1.0
    "THPF damping ratio, Y (surge)";
  parameter Real thpf_zeta_z(min = 0.1, max = 2, unit = "1") = 1.0
    "THPF damping ratio, Z (heave)";
  parameter Real thpf_wb_x(min = 0, max = 2, unit = "rad/s") = 0.3
    "THPF extra first-order break frequency (0: second order), X (sway)";
  parameter Real thpf_wb_y(min = 0, max = 2, unit = "rad/s") = 0.3
    "THPF extra first-order break frequency (0: second order), Y (surge)";
  parameter Real thpf_wb_z(min = 0, max = 2, unit = "rad/s") = 0.3
    "THPF extra first-order break frequency (0: second order), Z (heave)";
  // RHPF: rotational high-pass k s^2/(s^2 + 2 zeta wn s + wn^2) on the Euler-angle rates
  parameter Real rhpf_wn_x(min = 0, max = 5, unit = "rad/s") = 0.5
    "RHPF break frequency, about X (pitch)";
  parameter Real rhpf_wn_y(min = 0, max = 5, unit = "rad/s") = 0.5
    "RHPF break frequency, about Y (roll)";
  parameter Real rhpf_wn_z(min = 0, max = 5, unit = "rad/s") = 0.5
    "RHPF break frequency, about Z (yaw)";
  parameter Real rhpf_gain_x(min = 0, max = 1, unit = "1") = 1.0
    "RHPF gain, about X (pitch)";
  parameter Real rhpf_gain_y(min = 0, max = 1, unit = "1") = 1.0
    "RHPF gain, about Y (roll)";
  parameter Real rhpf_gain_z(min = 0, max = 1, unit = "1") = 1.0
    "RHPF gain, about Z (yaw)";
  parameter Real rhpf_zeta_x(min = 0.1, max = 2, unit = "1") = 1.0
    "RHPF damping ratio, about X (pitch)";
  parameter Real rhpf_zeta_y(min = 0.1, max = 2, unit = "1") = 1.0
    "RHPF damping ratio, about Y (roll)";
  parameter Real rhpf_zeta_z(min = 0.1, max = 2, unit = "1") = 1.0
    "RHPF damping ratio, about Z (yaw)";
  // TC and RL: tilt coordination (_x: f_x -> roll = -asin, _y: f_y -> pitch = +asin)
  parameter Real tc_tilt_limit_x(min = 0, max = 0.349066, unit = "rad") = 0.174533
    "TC maximum tilt angle, f_x -> roll (0.349 rad = 20 deg)";
  parameter Real tc_tilt_limit_y(min = 0, max = 0.349066, unit = "rad") = 0.174533
    "TC maximum tilt angle, f_y -> pitch (0.349 rad = 20 deg)";
  parameter Real tc_tilt_scale_x(min = 0, max = 2, unit = "1") = 1.0
    "TC tilt scale (1: tilt reproduces the low-passed scaled force), f_x -> roll";
  parameter Real tc_tilt_scale_y(min = 0, max = 2, unit = "1") = 1.0
    "TC tilt scale (1: tilt reproduces the low-passed scaled force), f_y -> pitch";
  parameter Real rl_rate_limit_x(min = 0, max = 0.261799, unit = "rad/s") = 0.0523599
    "RL maximum tilt rate, f_x -> roll (0.0524 rad/s = 3 deg/s)";
  parameter Real rl_rate_limit_y(min = 0, max = 0.261799, unit = "rad/s") = 0.0523599
    "RL maximum tilt rate, f_y -> pitch (0.0524 rad/s = 3 deg/s)";
  // LPF: tilt low-pass k wn^2/(s^2 + 2 zeta wn s + wn^2) on the scaled body specific force
  parameter Real lpf_wn_x(min = 0, max = 62.8319, unit = "rad/s") = 3.0
    "LPF break frequency, f_x -> roll (62.83 rad/s = 10 Hz)";
  parameter Real lpf_wn_y(min = 0, max = 62.8319, unit = "rad/s") = 3.0
    "LPF break frequency, f_y -> pitch (62.83 rad/s = 10 Hz)";
  parameter Real lpf_gain_x(min = 0, max = 1, unit = "1") = 1.0
    "LPF gain, f_x -> roll";
  parameter Real lpf_gain_y(min = 0, max = 1, unit = "1") = 1.0
    "LPF gain, f_y -> pitch";
  parameter Real lpf_zeta_x(min = 0.1, max = 2, unit = "1") = 1.0
    "LPF damping ratio, f_x -> roll";
  parameter Real lpf_zeta_y(min = 0.1, max = 2, unit = "1") = 1.0
    "LPF damping ratio, f_y -> pitch";
  // Numerics (not a gene): time constant of the saturated tracker that replaces the rate limiter.
  parameter Real tilt_track_T(min = 0.001, max = 1, unit = "s") = 0.01
    "Numerical: tilt tracking time constant of the rate limiter (not a tuning gene; > 0)";

  input Real f_x(unit = "m/s2") "Vehicle specific force, X (right), body frame";
  input Real f_y(unit = "m/s2") "Vehicle specific force, Y (forward), body frame";
  input Real f_z(unit = "m/s2", start = MCATune.Conventions.g)
    "Vehicle specific force, Z (up), body frame, +g at rest (its start: unconnected, the FMU is at rest)";
  input Real w_x(unit = "rad/s") "Vehicle angular velocity about X (pitch axis), body frame";
  input Real w_y(unit = "rad/s") "Vehicle angular velocity about Y (roll axis), body frame";
  input Real w_z(unit = "rad/s") "Vehicle angular velocity about Z (yaw axis), body frame";

  output Real x(unit = "m") "Commanded sway, inertial, from neutral";
  output Real y(unit = "m") "Commanded surge, inertial, from neutral";
  output Real z(unit = "m") "Commanded heave, inertial, from neutral";
  output Real roll(unit = "rad") "Commanded roll (rotational channel + tilt)";
  output Real pitch(unit = "rad") "Commanded pitch (rotational channel + tilt)";
  output Real yaw(unit = "rad") "Commanded yaw";
  output Real a_x(unit = "m/s2") "Commanded linear acceleration, X, inertial (THPF output)";
  output Real a_y(unit = "m/s2") "Commanded linear acceleration, Y, inertial (THPF output)";
  output Real a_z(unit = "m/s2") "Commanded linear acceleration, Z, inertial (THPF output)";
  output Real tilt_roll(unit = "rad") "Tilt-coordination roll (from f_x)";
  output Real tilt_pitch(unit = "rad") "Tilt-coordination pitch (from f_y)";

  // TA output: scaled specific force, body frame; z scales the deviation from 1 g so that a
  // vehicle at rest commands exactly 1 g whatever ta_scale_z.
  Real fs_x(unit = "m/s2") "TA-scaled specific force, X";
  Real fs_y(unit = "m/s2") "TA-scaled specific force, Y";
  Real fs_z(unit = "m/s2") "TA-scaled specific force, Z";

  MCATune.Conventions.BodyToInertial tx "TX";
  MCATune.Blocks.HighPass3 thp_x(k = thpf_gain_x, w_n = thpf_wn_x, zeta = thpf_zeta_x, w_b = thpf_wb_x) "THPF X";
  MCATune.Blocks.HighPass3 thp_y(k = thpf_gain_y, w_n = thpf_wn_y, zeta = thpf_zeta_y, w_b = thpf_wb_y) "THPF Y";
  MCATune.Blocks.HighPass3 thp_z(k = thpf_gain_z, w_n = thpf_wn_z, zeta = thpf_zeta_z, w_b = thpf_wb_z) "THPF Z";
  MCATune.Blocks.DoubleIntegrator di_x "DI X";
  MCATune.Blocks.DoubleIntegrator di_y "DI Y";
  MCATune.Blocks.DoubleIntegrator di_z "DI Z";

  MCATune.Conventions.BodyRatesToEulerRates rx "RX";
  MCATune.Blocks.HighPass2 rhp_x(k = rhpf_gain_x, w_n = rhpf_wn_x, zeta = rhpf_zeta_x) "RHPF about X (pitch rate)";
  MCATune.Blocks.HighPass2 rhp_y(k = rhpf_gain_y, w_n = rhpf_wn_y, zeta = rhpf_zeta_y) "RHPF about Y (roll rate)";
  MCATune.Blocks.HighPass2 rhp_z(k = rhpf_gain_z, w_n = rhpf_wn_z, zeta = rhpf_zeta_z) "RHPF about Z (yaw rate)";
  MCATune.Blocks.Integrator int_pitch "I pitch";
  MCATune.Blocks.Integrator int_roll "I roll";
  MCATune.Blocks.Integrator int_yaw "I yaw";

  MCATune.Blocks.LowPass2 lpf_x(k = lpf_gain_x, w_n = lpf_wn_x, zeta = lpf_zeta_x) "LPF f_x";
  MCATune.Blocks.LowPass2 lpf_y(k = lpf_gain_y, w_n = lpf_wn_y, zeta = lpf_zeta_y) "LPF f_y";
  MCATune.Blocks.TiltCoordination tc_x(scale = tc_tilt_scale_x, limit = tc_tilt_limit_x) "TC roll";
  MCATune.Blocks.TiltCoordination tc_y(scale = tc_tilt_scale_y, limit = tc_tilt_limit_y) "TC pitch";
  MCATune.Blocks.RateLimitedTracker rl_x(rate_limit = rl_rate_limit_x, T = tilt_track_T) "RL roll";
  MCATune.Blocks.RateLimitedTracker rl_y(rate_limit = rl_rate_limit_y, T = tilt_track_T) "RL pitch";

protected
  constant Real g = MCATune.Conventions.g "local copy: package constants cannot be used in equations directly";

equation
  // TA
  fs_x = ta_scale_x * f_x;
  fs_y = ta_scale_y * f_y;
  fs_z = g + ta_scale_z * (f_z - g);

  // TX: to the inertial frame with the commanded attitude, then remove gravity
  tx.roll = roll;
  tx.pitch = pitch;
  tx.yaw = yaw;
  tx.v_x = fs_x;
  tx.v_y = fs_y;
  tx.v_z = fs_z;

  // THPF and DI
  thp_x.u = tx.r_x;
  thp_y.u = tx.r_y;
  thp_z.u = tx.r_z - g;
  a_x = thp_x.y;
  a_y = thp_y.y;
  a_z = thp_z.y;
  di_x.u = a_x;
  di_y.u = a_y;
  di_z.u = a_z;
  x = di_x.y;
  y = di_y.y;
  z = di_z.y;

  // RA and RX
  rx.roll = roll;
  rx.pitch = pitch;
  rx.w_x = ra_scale_x * w_x;
  rx.w_y = ra_scale_y * w_y;
  rx.w_z = ra_scale_z * w_z;

  // RHPF and I
  rhp_x.u = rx.pitch_rate;
  rhp_y.u = rx.roll_rate;
  rhp_z.u = rx.yaw_rate;
  int_pitch.u = rhp_x.y;
  int_roll.u = rhp_y.y;
  int_yaw.u = rhp_z.y;

  // LPF, TC (signs of docs/conventions.md), RL
  lpf_x.u = fs_x;
  lpf_y.u = fs_y;
  tc_x.u = -lpf_x.y "roll tilt = -asin(f_x/g): a roll phi at rest gives f_x = -g sin(phi)";
  tc_y.u = lpf_y.y "pitch tilt = +asin(f_y/g): a pitch theta at rest gives f_y = +g sin(theta)";
  rl_x.u = tc_x.y;
  rl_y.u = tc_y.y;
  tilt_roll = rl_x.y;
  tilt_pitch = rl_y.y;

  // Commanded attitude
  roll = int_roll.y + tilt_roll;
  pitch = int_pitch.y + tilt_pitch;
  yaw = int_yaw.y;
  // Integrated with the explicit midpoint rule (RK2), not RK4: at the 10 ms sub-steps of a
  // tuning its fitness stays within 1e-6 relative of 1 ms RK4 sub-steps on the lap and the
  // C172 trace, for half the right-hand sides (docs/exporter.md, "Integration order").
  annotation(__MCATune(rkOrder = 2));
end ClassicalWashout;
