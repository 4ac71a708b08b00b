<?xml version="1.0"?>
<!--
  telemetric-sitl MAVLink dialect: the messages of the telemetric fix.
  The Python module is generated from this file with pymavlink's mavgen at
  first import (protocol/dialect.py); never edit generated code by hand.
-->
<mavlink>
  <include>common.xml</include>
  <dialect>43</dialect>
  <messages>
    <message id="43100" name="RANGING_BEACON">
      <description>A member's ranging beacon, sent in its TDMA slot: the synthetic send timestamp and the full-precision ECEF position it reports.</description>
      <field type="uint64_t" name="t_tx_ps" units="ps">Send time in the sender's clock, integer picoseconds since the scenario epoch.</field>
      <field type="double" name="x" units="m">Reported ECEF x.</field>
      <field type="double" name="y" units="m">Reported ECEF y.</field>
      <field type="double" name="z" units="m">Reported ECEF z.</field>
      <field type="uint32_t" name="frame">TDMA frame number.</field>
      <field type="float" name="accuracy" units="m">Stated 1-sigma accuracy of the reported position per axis.</field>
      <field type="uint8_t" name="slot">TDMA slot within the frame.</field>
      <extensions/>
      <field type="uint64_t" name="t_rx_leader_ps" units="ps">Two-way ranging: when the sender's clock read the arrival of the leader's beacon of this frame, integer picoseconds (0: not heard).</field>
      <field type="float" name="t_rx_leader_frac" units="ps">The fraction of a picosecond of t_rx_leader_ps, in [0, 1).</field>
      <field type="uint8_t" name="gnss">The reported position's source: 0 the sender's GNSS fix, 1 GNSS denied (its own navigation solution).</field>
      <field type="float" name="cov_xx" units="m^2">Covariance of the reported ECEF position, xx (all six 0: accuracy squared on each axis, no correlation).</field>
      <field type="float" name="cov_xy" units="m^2">Covariance, xy.</field>
      <field type="float" name="cov_xz" units="m^2">Covariance, xz.</field>
      <field type="float" name="cov_yy" units="m^2">Covariance, yy.</field>
      <field type="float" name="cov_yz" units="m^2">Covariance, yz.</field>
      <field type="float" name="cov_zz" units="m^2">Covariance, zz.</field>
    </message>
    <message id="43101" name="TELEMETRIC_FIX">
      <description>The leader's telemetric fix of one TDMA frame: position and clock bias from the members' pseudo-ranges.</description>
      <field type="uint64_t" name="t_epoch_ps" units="ps">Epoch of the fix in the leader's clock, picoseconds since the scenario epoch.</field>
      <field type="double" name="x" units="m">ECEF x.</field>
      <field type="double" name="y" units="m">ECEF y.</field>
      <field type="double" name="z" units="m">ECEF z.</field>
      <field type="double" name="bias" units="m">Clock bias b = c * dt.</field>
      <field type="uint32_t" name="frame">TDMA frame number.</field>
      <field type="float" name="gdop">Geometric dilution of precision.</field>
      <field type="float" name="hdop">Horizontal dilution of precision.</field>
      <field type="float" name="vdop">Vertical dilution of precision.</field>
      <field type="float" name="tdop">Time dilution of precision.</field>
      <field type="float" name="residual" units="m">RMS pseudo-range residual.</field>
      <field type="uint16_t" name="status">FixStatus flags; 0 is a clean fix.</field>
      <field type="uint8_t" name="members_used">Number of pseudo-ranges used (0: no fix in this frame).</field>
      <field type="uint8_t" name="members_heard">Number of members heard in this frame.</field>
      <extensions/>
      <field type="float" name="sigma_h" units="m">Horizontal 1-sigma of the fix from the estimator's covariance (NaN: none).</field>
      <field type="float" name="sigma_v" units="m">Vertical 1-sigma of the fix from the estimator's covariance (NaN: none).</field>
    </message>
    <message id="43102" name="SIM_TRUTH">
      <description>Simulation only: the sender's true state, read by the emulated radio and the ground monitor, never by flight software.</description>
      <field type="uint64_t" name="t_ps" units="ps">True time, picoseconds since the scenario epoch.</field>
      <field type="double" name="x" units="m">True ECEF x.</field>
      <field type="double" name="y" units="m">True ECEF y.</field>
      <field type="double" name="z" units="m">True ECEF z.</field>
      <field type="double" name="bias" units="m">True clock bias of the sender, c * (local - true time).</field>
      <field type="double" name="t_frac_ps" units="ps">Fraction of a picosecond to add to t_ps.</field>
      <field type="uint32_t" name="frame">TDMA frame number.</field>
      <field type="float" name="vx" units="m/s">True ECEF velocity x.</field>
      <field type="float" name="vy" units="m/s">True ECEF velocity y.</field>
      <field type="float" name="vz" units="m/s">True ECEF velocity z.</field>
    </message>
  </messages>
</mavlink>
