<?xml version="1.0"?>
<!-- rcaapf project dialect: radio readings from the ground base stations (GBSs).
     Message ids are outside the ranges common.xml and the major autopilot dialects use. -->
<mavlink>
  <version>3</version>
  <dialect>0</dialect>
  <messages>
    <message id="52600" name="RCAAPF_RSS">
      <description>One received-signal-strength reading of a ground base station, as the onboard radio measured it (the paper's eq. (4)).</description>
      <field type="uint64_t" name="time_usec" units="us">Simulation time of the reading (since boot).</field>
      <field type="float" name="rss_dbm" units="dBm">Received signal strength.</field>
      <field type="uint8_t" name="gbs_id">Ground base station id.</field>
    </message>
    <message id="52601" name="RCAAPF_GBS">
      <description>A ground base station's site and path-loss model (the paper's eq. (4): P = p0_dbm - 10 alpha log10(d)). Sent at a low rate.</description>
      <field type="int32_t" name="lat" units="degE7">Antenna latitude (WGS84).</field>
      <field type="int32_t" name="lon" units="degE7">Antenna longitude (WGS84).</field>
      <field type="float" name="north_m" units="m">Antenna position north of home (local NED).</field>
      <field type="float" name="east_m" units="m">Antenna position east of home (local NED).</field>
      <field type="float" name="up_m" units="m">Antenna height above home.</field>
      <field type="float" name="p0_dbm" units="dBm">Received power at 1 m.</field>
      <field type="float" name="alpha">Path-loss exponent.</field>
      <field type="uint8_t" name="gbs_id">Ground base station id.</field>
      <field type="uint8_t" name="count">Number of ground base stations.</field>
    </message>
  </messages>
</mavlink>
