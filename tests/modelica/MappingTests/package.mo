within;
package MappingTests
  "One platform twice: with the contract's names, and with a vendor's scales, offsets and signs"
  // tests/test_inspect.py probes both, the second through a mapping that undoes its scales and
  // offsets: through the platform binding both must answer alike.
  partial model PoseServoBase
    "Six decoupled, critically damped position servos: q'' = w^2 (q_cmd - q) - 2 zeta w q'"
    parameter Real w(unit = "rad/s", min = 1, max = 500) = 40.0 "servo natural frequency";
    parameter Real zeta(min = 0.5, max = 3) = 1.0 "servo damping ratio";
    Real q_cmd[6] "commanded pose relative to neutral: x y z (m), roll pitch yaw (rad)";
    Real q[6](each start = 0, each fixed = true) "actual pose relative to neutral";
    Real qd[6](each start = 0, each fixed = true) "pose rates";
  equation
    for i in 1:6 loop
      der(q[i]) = qd[i];
      der(qd[i]) = w*w*(q_cmd[i] - q[i]) - 2*zeta*w*qd[i];
    end for;
  end PoseServoBase;

  model PoseServo "the contract's names and units"
    extends PoseServoBase;
    input Real cmd_x(unit = "m");
    input Real cmd_y(unit = "m");
    input Real cmd_z(unit = "m");
    input Real cmd_roll(unit = "rad");
    input Real cmd_pitch(unit = "rad");
    input Real cmd_yaw(unit = "rad");
    output Real x(unit = "m");
    output Real y(unit = "m");
    output Real z(unit = "m");
    output Real roll(unit = "rad");
    output Real pitch(unit = "rad");
    output Real yaw(unit = "rad");
  equation
    q_cmd[1] = cmd_x;
    q_cmd[2] = cmd_y;
    q_cmd[3] = cmd_z;
    q_cmd[4] = cmd_roll;
    q_cmd[5] = cmd_pitch;
    q_cmd[6] = cmd_yaw;
    x = q[1];
    y = q[2];
    z = q[3];
    roll = q[4];
    pitch = q[5];
    yaw = q[6];
  end PoseServo;

  model ScaledPoseServo
    "the same servos in a vendor's terms: mm and deg, heave positive down about an absolute height, a flipped pitch, yaw as a heading about 90 deg"
    extends PoseServoBase;
    constant Real deg = 57.29577951308232 "deg per rad";
    input Real sway_sp_mm(unit = "mm") "= 1000 x";
    input Real surge_sp_mm(unit = "mm") "= 1000 y";
    input Real height_sp_mm(unit = "mm") "= -1000 z + 1500 (positive down, absolute)";
    input Real roll_sp_deg(unit = "deg") "= deg roll";
    input Real pitch_sp_deg(unit = "deg") "= -deg pitch + 2";
    input Real heading_sp_deg(unit = "deg") "= deg yaw + 90";
    output Real sway_fb_mm(unit = "mm") "= 1000 x";
    output Real surge_fb_mm(unit = "mm") "= 1000 y";
    output Real height_fb_mm(unit = "mm") "= -1000 z + 1200 (another reference than the setpoint)";
    output Real roll_fb_deg(unit = "deg") "= deg roll";
    output Real pitch_fb_deg(unit = "deg") "= -deg pitch - 3";
    output Real heading_fb_deg(unit = "deg") "= deg yaw + 90";
  equation
    q_cmd[1] = sway_sp_mm/1000;
    q_cmd[2] = surge_sp_mm/1000;
    q_cmd[3] = (height_sp_mm - 1500)/(-1000);
    q_cmd[4] = roll_sp_deg/deg;
    q_cmd[5] = (pitch_sp_deg - 2)/(-deg);
    q_cmd[6] = (heading_sp_deg - 90)/deg;
    sway_fb_mm = 1000*q[1];
    surge_fb_mm = 1000*q[2];
    height_fb_mm = -1000*q[3] + 1200;
    roll_fb_deg = deg*q[4];
    pitch_fb_deg = -deg*q[5] - 3;
    heading_fb_deg = deg*q[6] + 90;
  end ScaledPoseServo;
end MappingTests;
