# Palm geometry and cable transmission (read by PalmTransmission.from_dict on the mapping
# under `palm:`).  ROS-parameter style: the lead merges this block into the node configs
# under <node>: ros__parameters:, giving parameters such as palm.servos.palm_1.zero_offset.
# Units SI: metres and radians.  Write every float with a decimal point so ROS types it
# as double.
#
# Model: L1 = l1_at_zero + direction * spool_radius * (angle - zero_offset), with angle the
# servo angle from its centre tick 2048 (4096 ticks/rev).  Construction refuses a config
# whose L1 limits need angles outside a servo's limits, or whose angle limits reach outside
# the palm workspace (0, link_length/sqrt(3)) = (0, 0.0692820) m.
palm:
  link_length: 0.12        # L, every link of the Bricard palm [m] (prototype: 120 mm)
  spool_radius: 0.011      # cable spool radius of the palm servos [m]
  l1_at_zero: 0.0345       # L1 when a servo sits at its zero_offset [m] (mid stroke)
  l1_min: 0.003            # smallest commanded L1 [m]: 3 mm short of the closed singularity
  l1_max: 0.066            # largest commanded L1 [m]: 3.3 mm short of the flat singularity
  servos:                  # one per M joint: palm_1 pulls M1 (on +x), palm_2 M2, palm_3 M3
    palm_1:
      zero_offset: 0.0     # servo angle [rad] at which L1 = l1_at_zero
      direction: 1         # +1: a positive angle opens the palm (L1 grows); -1: the reverse
      min_angle: -3.0      # servo angle limits [rad]; L1 limits need +-2.864 rad here
      max_angle: 3.0
    palm_2:
      zero_offset: 0.0
      direction: 1
      min_angle: -3.0
      max_angle: 3.0
    palm_3:
      zero_offset: 0.0
      direction: 1
      min_angle: -3.0
      max_angle: 3.0
