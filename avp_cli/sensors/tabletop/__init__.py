"""The table-top experiment kind: solids in their stable poses on a table, frustum cameras on a hemisphere,
the state (x, y, z, yaw) of every class × stable pose hypothesis."""
