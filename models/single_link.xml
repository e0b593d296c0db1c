<!--
  Single-link flexible-joint robot (FJR), paper_table nominal values
  (fjr_mj.params.preset("paper_table"); paper Tables I-II, eq. 9-11 and 40).

    I q'' + m g lc sin q + fv q' = Uc,        Uc = K (theta - q) + D (theta' - q')
    J theta'' + (B + Km Kb / R) theta' + f2(theta') + Uc = (Km / R) V

  q = link angle from hanging down (q = pi is upright), theta = motor angle on the link side of
  the gearbox. The chain moves in the vertical x-z plane, hinge axes along y, gravity along -z.

  Building blocks (fjr_mj.model.build_spec repeats them for n links, link i+1's rotor and link
  bodies being children of link i at distance l_i along the link):
    body  rotor{i}   hinge motor{i}: armature = J, damping = B. MuJoCo needs a positive mass on a
                     moving body: 1e-9 kg with 1e-12 kg m^2 at the axis (perturbs M(q) by about
                     1e-9 kg * l^2 ~ 3e-10 kg m^2 for carried rotors; nothing for rotor1).
    body  link{i}    hinge link{i} at the same axis: damping = fv; inertial m at lc along the link,
                     inertia about the COM  I - m lc^2.
    tendon spring{i} fixed, coef +1 on motor{i}, -1 on link{i}: length theta - q, springlength 0,
                     stiffness "K 0 K3" (MuJoCo's polynomial tendon spring: force
                     -(K x + K2 x^2 + K3 x^3)), damping D.
    actuator motor{i} general on motor{i}: force (Km/R) ctrl - (Km Kb / R) theta', ctrl = volts.
  extension friction{i}: an instance of the fjr.feeny_moon passive engine plugin on motor{i}:
                     qfrc_passive -= f2(theta'), f2(v) = fc (mu_k + (1 - mu_k) sech(beta v))
                     tanh(alpha v) (paper eq. 9). The plugin ships with fjr_mj and is registered
                     by `import fjr_mj`; after that, mujoco.MjModel.from_xml_path(this file) and
                     `fjr-mj view` give the same physics as fjr_mj's own runs.
                     paper_table: fc = 0.1 N m, mu_k = 0.6, alpha = 50 s/rad, beta = 10 s/rad.
  Geoms are for drawing only: no contacts, no mass (every body has an explicit inertial).
  paper_table: Km/R = 3.3/9 = 0.36666666666666664 N m/V, Km Kb/R = 3.3*5.62/9 = 2.0606666666666666
  (written to 17 digits, the doubles fjr_mj computes, so this file and fjr_mj.model agree bit for bit).
-->
<mujoco model="fjr_single_link">
  <compiler angle="radian" autolimits="true"/>
  <!-- arena for MjData: a 7-link chain uses ~21 KB (implicit integrator), so 256 KB leaves
       room; the 13 MB default would make a batch of 1000 persistent simulations weigh GBs -->
  <size memory="256K"/>
  <option timestep="0.0005" integrator="RK4" gravity="0 0 -9.8">
    <flag contact="disable"/>
  </option>

  <visual>
    <global azimuth="90" elevation="-10"/>
  </visual>

  <extension>
    <plugin plugin="fjr.feeny_moon">
      <instance name="friction1">
        <config key="joint" value="motor1"/>
        <config key="coulomb" value="0.1"/>
        <config key="mu_k" value="0.6"/>
        <config key="alpha" value="50.0"/>
        <config key="beta" value="10.0"/>
      </instance>
    </plugin>
  </extension>

  <default>
    <default class="fjr">
      <joint type="hinge" axis="0 1 0" limited="false"/>
      <geom contype="0" conaffinity="0" group="1" density="0"/>
      <default class="rotor">
        <joint armature="2.15" damping="0"/>
        <geom type="cylinder" size="0.05 0.02" pos="0 0.06 0" euler="1.5707963267948966 0 0"
              rgba="0.35 0.35 0.4 1"/>
      </default>
      <default class="link">
        <joint damping="1.53"/>
        <geom type="capsule" size="0.015" rgba="0.85 0.45 0.1 1"/>
      </default>
      <default class="spring">
        <tendon springlength="0" stiffness="3.33 0 0" damping="1.2" rgba="0.2 0.6 0.9 1"/>
      </default>
      <default class="motor">
        <general gaintype="fixed" biastype="affine" ctrllimited="false"
                 gainprm="0.36666666666666664" biasprm="0 0 -2.0606666666666666"/>
      </default>
    </default>
  </default>

  <worldbody>
    <light name="top" pos="0 -1.5 2" dir="0 1 -1" directional="true"/>
    <body name="rotor1" childclass="rotor" pos="0 0 0">
      <inertial pos="0 0 0" mass="1e-9" diaginertia="1e-12 1e-12 1e-12"/>
      <joint name="motor1"/>
      <geom name="rotor1"/>
    </body>
    <body name="link1" childclass="link" pos="0 0 0">
      <!-- m = 0.12 kg at lc = 0.53 m; I_com = I - m lc^2 = 0.083 - 0.12*0.53^2 = 0.049292 -->
      <inertial pos="0 0 -0.53" mass="0.12" diaginertia="0.049292 0.049292 0.049292"/>
      <joint name="link1"/>
      <geom name="link1" fromto="0 0 0 0 0 -0.53"/>
    </body>
  </worldbody>

  <tendon>
    <fixed name="spring1" class="spring">
      <joint joint="motor1" coef="1"/>
      <joint joint="link1" coef="-1"/>
    </fixed>
  </tendon>

  <actuator>
    <general name="motor1" class="motor" joint="motor1"/>
  </actuator>
</mujoco>
