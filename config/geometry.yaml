# The hand's geometry and mass properties (read by HandGeometry.from_dict; the defaults of
# bricard_hand_kinematics.hand_geometry, a test keeps them equal).  One source for the URDF
# (robot_description, hand_description), the simulators' worlds and the joint estimates in
# joint_states.  ROS-parameter style: under <node>: ros__parameters: these give parameters
# such as finger.phalanx_lengths and palm.link_width.  Units SI: metres, kilograms, radians,
# N m/rad.  Floats carry a decimal point so ROS types them as double.
#
# Where each value comes from: "paper" is the paper's text (Table II, section V); everything
# else is a stated assumption for a hand of this size, with its reason.  The paper gives no
# finger dimensions; the finger below is a physical design choice (springs, transmission,
# reach), never fitted to the grasp results.  The planar simulator keeps its own simplified
# finger (HandPhysicsConfig; see docs/hand-physics.md).  Masses: the paper's hand is
# high-carbon steel (section V), so mass = 7850 kg/m^3 x the part's bounding volume x a fill
# fraction (the share of that volume that is metal), stated per part; weigh the parts of a
# real hand and put the figures here.
#
# palm.link_length and palm.spool_radius are the cable transmission's (config/palm.yaml):
# the geometry reads them there, they are not repeated here.
palm:
  # Six identical links, L long (palm.link_length, paper Table II: 120 mm).  Cross-section:
  # assumed 15 x 5 mm steel bar; fill 0.6 (bores for the joint bearings, lightening slots):
  # 7850 x 0.120 x 0.015 x 0.005 x 0.6 = 0.042 kg.
  link_width: 0.015
  link_thickness: 0.005
  link_mass: 0.042
  # Base plate carrying the three rails: a disc, assumed; radius just beyond the rails;
  # fill 0.5 (pockets): 7850 x pi x 0.095^2 x 0.005 x 0.5 = 0.56 kg.
  base_radius: 0.095
  base_thickness: 0.005
  base_mass: 0.56
  # One low-friction linear guide per M joint (paper section V: "connected to the base
  # through a low-friction linear guide rail"), radial, from the palm axis outwards.  Size
  # assumed: a size-9 miniature guide as catalogued (rail 9 x 6.5 mm at 0.38 kg/m; carriage
  # 29 x 20 mm, 16 g; rail and carriage 10 mm high together).  The rail must reach the flat
  # palm's L1 = L/sqrt(3) = 69.3 mm.
  rail_length: 0.08
  rail_width: 0.009
  rail_height: 0.0065
  rail_mass: 0.030
  carriage_length: 0.029
  carriage_width: 0.020
  carriage_height: 0.010
  carriage_mass: 0.016
  # The block on each carriage that holds the M joint's pin.  The M axis tilts with the
  # configuration (from radial at the closed palm to 30 degrees below it, flat), so the block
  # turns on the carriage about the tangential axis.  Assumed 12 mm cube, fill 0.5: 7 g.
  pin_block_size: 0.012
  pin_block_mass: 0.007
  # Palm servo cable spools (radius: palm.spool_radius); assumed 8 mm wide, fill 0.5: 12 g.
  spool_width: 0.008
  spool_mass: 0.012

finger:
  # Three sections per finger: base, middle phalanx, fingertip (paper section V), on
  # bearing-supported revolute joints.  The paper gives no lengths.  Sized for reach: the
  # paper's tested objects start at 17 mm and section V claims closed-grip manipulation with
  # the fully extended palm, so a finger closing from open to full flexion must pass the
  # palm axis from the open preset's N joints (L3 = 30 mm, L2 = 133 mm from the axis).
  # Closing base-first (the springs below), a finger of 65 + 45 + 35 = 145 mm does (its
  # centreline crosses the axis; a test checks it), the 125 mm finger the planar simulator
  # assumes stays about 16 mm short of it.  Proportions about 1 : 0.7 : 0.55, a human
  # finger's order (base longest), about the palm's 120 mm link.
  phalanx_lengths: [0.065, 0.045, 0.035]
  # Cross-section assumed 16 x 16 mm (the simulator's 8 mm capsule radius); a steel channel
  # of 1.5 mm walls fills about 0.3 of it: 7850 x 0.016^2 x length x 0.3.
  phalanx_width: 0.016
  phalanx_thickness: 0.016
  phalanx_masses: [0.039, 0.027, 0.021]
  # Flexion range of each joint [rad]: 0 is the straight, open finger (its stop), positive
  # bends it towards the palm axis.  Assumed, as the simulator's 1.6 rad limit.
  joint_min: [0.0, 0.0, 0.0]
  joint_max: [1.6, 1.6, 1.6]
  # Torsion springs open the finger (paper section V; the paper gives no stiffness).  An
  # underactuated tendon finger is built to flex proximal-first and wrap: the distal joint
  # stiffer than the proximal one (Dollar & Howe's SDM hand, Yale OpenHand), so under one
  # tendon the base phalanx closes first and the tip curls around the object last.  A tip
  # softer than the base makes a hook that closes tip-first and pushes small objects away.
  # Assumed: each joint twice as stiff as the one before it (1 : 2 : 4), a proximal joint of
  # 0.05 N m/rad.  Rest angles: each spring is wound past the open stop so that all three
  # hold the open finger with the same torque, 0.2 rad x the three springs in series
  # (5.7 mN m): rest_i = -0.2 x (1/k_i) / sum(1/k).  With that preload the joints start to
  # bend together and share the flexion like their compliances (57/29/14 %) where the
  # finger's weight does not bend them (lying flat).  Hanging fingers down, the weight of
  # the phalanges beyond a joint adds to its spring, most at the base, and the free finger
  # shares it about 40/37/23 % (docs/mujoco.md, section 8).  The planar simulator keeps its
  # own simplified finger (HandPhysicsConfig, docs/hand-physics.md).
  spring_stiffness: [0.05, 0.10, 0.20]
  spring_rest_angles: [-0.114286, -0.057143, -0.028571]
  # One tendon per finger (paper section V) over a pulley at each joint: its moment arm.
  # Assumed 8 mm, equal at the three joints.
  pulley_radii: [0.008, 0.008, 0.008]
  # The finger servo's tendon spool.  Its radius is chosen so that the finger servo's goal
  # range gives the finger its full flexion: the grasp controller closes to
  # closed_angles_rad = 2.5 rad (config/hand.yaml, inside the driver's 2.6 rad limit), and
  # the tendon then takes up the joints' whole range, 8 mm x (1.6 + 1.6 + 1.6) rad =
  # 38.4 mm, so r = 38.4 mm / 2.5 rad = 15.36 mm.  A smaller spool leaves flexion the joints
  # allow unreachable.  Width 8 mm, fill 0.6: 28 g.
  spool_radius: 0.01536
  spool_width: 0.008
  spool_mass: 0.028
  # The finger stands on its N joint (paper section V: "mounted on the Bricard palm via
  # mechanical connectors"), through a connector that keeps it parallel to the palm axis,
  # opening radially (assumed, as the simulator); its first joint sits at N_i (offsets 0).
  # Connector assumed 16 x 16 x 10 mm, fill 0.5: 10 g.
  mount_radial_offset: 0.0
  mount_axial_offset: 0.0
  mount_mass: 0.010
  # Finger servo calibration, per servo (finger_1, finger_2, finger_3): the angle at which the
  # open finger's tendon is just taut, and which way the servo winds it.  The simulated hand
  # is 0.0 and +1; calibrate a real hand.
  servo_open_angles: [0.0, 0.0, 0.0]
  tendon_directions: [1, 1, 1]
  # Fingertip pad: the RP-C7.6-ST thin-film pressure sensor (paper section V) has a round
  # sensing area of 7.6 mm (the part name).  Its centre sits on the tip phalanx's palmar
  # face, 10 mm from the fingertip's end, in its pulp where a fingertip meets what it
  # holds (assumed): 25 mm from the tip joint of the 35 mm tip.  Frame finger_N_tip is
  # there, z along the pad's outward normal (finger_N/force: force.z is the normal force
  # pressing on the pad).
  pad_diameter: 0.0076
  pad_position: 0.025
