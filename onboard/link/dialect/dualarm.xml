<?xml version="1.0"?>
<!-- Project dialect of the dual-arm tracked robot. The single source of the generated Python code
     (onboard/link/dialect_loader.py runs pymavlink's mavgen on this file at first use).
     Message ids 53200..53299 are reserved for this project (plus the standard PROTOCOL_VERSION and COMMAND_CANCEL, see below); tests/test_link_dialect.py proves none of them
     collides with pymavlink's `all` dialect. Commands use the MAV_CMD_USER_* range (31010..31014). -->
<mavlink>
  <include>common.xml</include>
  <version>1</version>
  <dialect>53</dialect>
  <enums>
    <enum name="DUALARM_CUSTOM_MODE">
      <description>Teleop mode, sent in HEARTBEAT.custom_mode and set with MAV_CMD_DO_SET_MODE param2.</description>
      <entry value="0" name="DUALARM_CUSTOM_MODE_CARTESIAN"><description>Sticks move the selected arm's tool on straight lines.</description></entry>
      <entry value="1" name="DUALARM_CUSTOM_MODE_JOINT"><description>Joint moves towards presets (paper eq. 1).</description></entry>
      <entry value="2" name="DUALARM_CUSTOM_MODE_BASE"><description>Sticks drive the tracked base: x forward speed, r turn rate.</description></entry>
    </enum>
    <enum name="DUALARM_CMD">
      <description>Project commands (COMMAND_LONG.command), in the MAV_CMD_USER_* range.</description>
      <entry value="31010" name="DUALARM_CMD_PRESET_SWITCH">
        <description>Plan and move to a preset configuration. Answered IN_PROGRESS with progress, then ACCEPTED or FAILED (reason in STATUSTEXT).</description>
        <param index="1">Arm (DUALARM_ARM): the index of an arm in the vehicle's arm list (DUALARM_ROBOT_INFO), 2 both arms of a two-arm vehicle, 255 every arm.</param>
        <param index="2">Preset (DUALARM_PRESET): the index of a preset in each arm's preset list (DUALARM_ROBOT_INFO), or 255 a random safe configuration.</param>
      </entry>
      <entry value="31011" name="DUALARM_CMD_FAULT_RESET">
        <description>Clear latched faults (drive faults, e-stop latch once the e-stop is released).</description>
      </entry>
      <entry value="31012" name="DUALARM_CMD_HOME">
        <description>Reference unreferenced joints by their configured homing method (CiA 402 homing mode, 0x6098), each joint held at its configured home position (a fixture). Refused while the e-stop is latched, a switch runs, the sticks are not neutral or a drive fault other than "not referenced" is latched. ACCEPTED: homing started (DUALARM_SYSTEM_STATUS.can_joints_unreferenced_mask clears as each joint is referenced; a failure is reported as a drive fault).</description>
        <param index="1">Joint index in the vehicle's joint list (DUALARM_JOINT_STATE order, named by DUALARM_ROBOT_INFO), or NaN / -1: every unreferenced joint configured for homing.</param>
      </entry>
    </enum>
    <enum name="DUALARM_ARM">
      <description>An arm by its index in the vehicle's arm list (DUALARM_ROBOT_INFO; 0 to 3), or all of them.</description>
      <entry value="0" name="DUALARM_ARM_LONG"><description>The vehicle's first arm (the long arm on the turret of the project's robot).</description></entry>
      <entry value="1" name="DUALARM_ARM_SHORT"><description>The vehicle's second arm (the short arm at the front of the project's robot).</description></entry>
      <entry value="2" name="DUALARM_ARM_BOTH"><description>Both arms of a two-arm vehicle (the third arm of a vehicle with more).</description></entry>
      <entry value="255" name="DUALARM_ARM_ALL"><description>Every arm of the vehicle.</description></entry>
    </enum>
    <enum name="DUALARM_ROBOT_ITEM">
      <description>What a DUALARM_ROBOT_INFO message names.</description>
      <entry value="0" name="DUALARM_ROBOT_ITEM_ARM"><description>A teleoperated arm (its index is the DUALARM_ARM number).</description></entry>
      <entry value="1" name="DUALARM_ROBOT_ITEM_JOINT"><description>A joint (its index is its slot in DUALARM_JOINT_STATE and the bit of the joint masks).</description></entry>
      <entry value="2" name="DUALARM_ROBOT_ITEM_PRESET"><description>A preset of one arm (its index is the DUALARM_CMD_PRESET_SWITCH param2 number).</description></entry>
    </enum>
    <enum name="DUALARM_PRESET">
      <entry value="0" name="DUALARM_PRESET_FOLDED"><description>Folded for driving.</description></entry>
      <entry value="1" name="DUALARM_PRESET_EXTENDED"><description>Extended for ground work.</description></entry>
      <entry value="255" name="DUALARM_PRESET_RANDOM"><description>A seeded random safe configuration of both arms (paper 5.3); param3 = seed.</description></entry>
    </enum>
    <enum name="DUALARM_SAFETY_CODE" bitmask="true">
      <description>Every reason motion is slowed or halted (bits of DUALARM_SAFETY_STATUS.active_codes).</description>
      <entry value="1" name="DUALARM_SAFETY_CODE_STALE_INPUT"><description>Operator input older than safety.stale_input_s: motion held.</description></entry>
      <entry value="2" name="DUALARM_SAFETY_CODE_LINK_LOST"><description>No operator heartbeat for safety.link_lost_s: controlled stop, then disarm.</description></entry>
      <entry value="4" name="DUALARM_SAFETY_CODE_WAIT_FOR_NEUTRAL"><description>After stale input or link loss: sticks must return to neutral before motion resumes.</description></entry>
      <entry value="8" name="DUALARM_SAFETY_CODE_DISARMED"><description>Disarmed: motion held.</description></entry>
      <entry value="16" name="DUALARM_SAFETY_CODE_DEADMAN_RELEASED"><description>Deadman not held: motion held.</description></entry>
      <entry value="32" name="DUALARM_SAFETY_CODE_ESTOP_LATCHED"><description>Emergency stop latched until an explicit reset with sticks neutral.</description></entry>
      <entry value="64" name="DUALARM_SAFETY_CODE_WALL_CONTACT"><description>A tool or wall frame is at a virtual wall; the outward component is cleared.</description></entry>
      <entry value="128" name="DUALARM_SAFETY_CODE_DECELERATE_FOR_WALL"><description>Outward motion slowed to stop at a wall.</description></entry>
      <entry value="256" name="DUALARM_SAFETY_CODE_DECELERATE_FOR_COLLISION"><description>Approaching motion scaled down between the threshold and d0 (paper 4.3 state 1/2).</description></entry>
      <entry value="512" name="DUALARM_SAFETY_CODE_HALT_FOR_COLLISION"><description>Approaching motion halted at d0.</description></entry>
      <entry value="1024" name="DUALARM_SAFETY_CODE_DECELERATE_FOR_SINGULARITY"><description>IK near a singularity: motion slowed.</description></entry>
      <entry value="2048" name="DUALARM_SAFETY_CODE_HALT_FOR_SINGULARITY"><description>IK at a singularity: motion toward it halted.</description></entry>
      <entry value="4096" name="DUALARM_SAFETY_CODE_JOINT_BOUND"><description>A joint at its position limit (minus the margin).</description></entry>
      <entry value="8192" name="DUALARM_SAFETY_CODE_VELOCITY_LIMITED"><description>A joint velocity clamped.</description></entry>
      <entry value="16384" name="DUALARM_SAFETY_CODE_ACCELERATION_LIMITED"><description>A joint acceleration clamped.</description></entry>
      <entry value="32768" name="DUALARM_SAFETY_CODE_FINAL_CHECK_HOLD"><description>The candidate setpoint failed the exact check: brake or hold instead.</description></entry>
      <entry value="65536" name="DUALARM_SAFETY_CODE_FAULT"><description>Non-finite or malformed request or input: hold.</description></entry>
      <entry value="131072" name="DUALARM_SAFETY_CODE_DRIVE_FAULT"><description>A CAN drive fault is latched (heartbeat, EMCY, following error): quick stop until a fault reset.</description></entry>
      <entry value="262144" name="DUALARM_SAFETY_CODE_PLANNING"><description>A configuration switch is being planned: the arms hold.</description></entry>
      <entry value="524288" name="DUALARM_SAFETY_CODE_PLANNED_MOTION"><description>A planned configuration switch moves the arms; teleop ignored.</description></entry>
      <entry value="1048576" name="DUALARM_SAFETY_CODE_PLANNER_FAILED"><description>The last configuration switch failed (see STATUSTEXT).</description></entry>
      <entry value="2147483648" name="DUALARM_SAFETY_CODE_OTHER"><description>A code this dialect does not name; see STATUSTEXT.</description></entry>
    </enum>
    <enum name="DUALARM_WALL" bitmask="true">
      <description>The six virtual walls of an arm's box (paper eq. 2-4), in the arm base frame.</description>
      <entry value="1" name="DUALARM_WALL_X_MIN"/>
      <entry value="2" name="DUALARM_WALL_X_MAX"/>
      <entry value="4" name="DUALARM_WALL_Y_MIN"/>
      <entry value="8" name="DUALARM_WALL_Y_MAX"/>
      <entry value="16" name="DUALARM_WALL_Z_MIN"/>
      <entry value="32" name="DUALARM_WALL_Z_MAX"/>
    </enum>
    <enum name="DUALARM_COLLISION_STATE">
      <description>Self-collision protection state (paper: 0 normal, 1 limited, 2 operator input while limited).</description>
      <entry value="0" name="DUALARM_COLLISION_STATE_NORMAL"/>
      <entry value="1" name="DUALARM_COLLISION_STATE_LIMITED"/>
      <entry value="2" name="DUALARM_COLLISION_STATE_INPUT_WHILE_LIMITED"/>
    </enum>
    <enum name="DUALARM_PLANNER_STATE">
      <entry value="0" name="DUALARM_PLANNER_STATE_IDLE"/>
      <entry value="1" name="DUALARM_PLANNER_STATE_PLANNING"/>
      <entry value="2" name="DUALARM_PLANNER_STATE_MOVING"/>
      <entry value="3" name="DUALARM_PLANNER_STATE_SUCCEEDED"/>
      <entry value="4" name="DUALARM_PLANNER_STATE_FAILED"/>
    </enum>
    <enum name="DUALARM_CAN_STATE">
      <entry value="0" name="DUALARM_CAN_STATE_OK"/>
      <entry value="1" name="DUALARM_CAN_STATE_DEGRADED"><description>Missed heartbeats or high bus load.</description></entry>
      <entry value="2" name="DUALARM_CAN_STATE_FAULT"><description>A node lost or in fault.</description></entry>
      <entry value="3" name="DUALARM_CAN_STATE_OFFLINE"><description>Bus down.</description></entry>
    </enum>
  </enums>
  <messages>
    <!-- PROTOCOL_VERSION (#300) is answered to MAV_CMD_REQUEST_MESSAGE / MAV_CMD_REQUEST_PROTOCOL_VERSION, but the
         common.xml shipped with pymavlink 2.4.50 no longer defines it; this is the standard definition verbatim
         (CRC extra 217), the one message of this file outside the private id range. -->
    <message id="300" name="PROTOCOL_VERSION">
      <description>Version and capability of protocol version.</description>
      <field type="uint16_t" name="version">Currently active MAVLink version number * 100: v1.0 is 100, v2.0 is 200, etc.</field>
      <field type="uint16_t" name="min_version">Minimum MAVLink version supported</field>
      <field type="uint16_t" name="max_version">Maximum MAVLink version supported (set to the same value as version by default)</field>
      <field type="uint8_t[8]" name="spec_version_hash">The first 8 bytes (not characters printed in hex!) of the git hash.</field>
      <field type="uint8_t[8]" name="library_version_hash">The first 8 bytes (not characters printed in hex!) of the git hash.</field>
    </message>
    <!-- COMMAND_CANCEL (#80): the standard definition verbatim (CRC extra 14); pymavlink 2.4.50's common.xml does
         not have it yet, stock clients (MAVSDK) send it to stop a long-running command (the preset switch). -->
    <message id="80" name="COMMAND_CANCEL">
      <description>Cancel a long running command. The target system should respond with a COMMAND_ACK to the original command with result=MAV_RESULT_CANCELLED if the long running process was cancelled. If it has already completed, the cancel action can be ignored. The cancel action can be retried until some sort of acknowledgement to the original command has been received. The command microservice is documented at https://mavlink.io/en/services/command.html</description>
      <field type="uint8_t" name="target_system">System executing long running command. Should not be broadcast (0).</field>
      <field type="uint8_t" name="target_component">Component executing long running command.</field>
      <field type="uint16_t" name="command" enum="MAV_CMD">Command ID (of command to cancel).</field>
    </message>
    <message id="53200" name="DUALARM_JOINT_STATE">
      <description>All 18 joints in the fixed order of onboard/link/telemetry.py JOINT_NAMES (long arm 7, short arm 7, base 4).</description>
      <field type="uint32_t" name="time_boot_ms" units="ms">Timestamp (time since system boot).</field>
      <field type="float[18]" name="position">Joint positions (rad, m for grippers; track angles wrapped).</field>
      <field type="float[18]" name="velocity">Joint velocities (rad/s, m/s for grippers).</field>
      <extensions/>
      <field type="uint8_t" name="first_index">Index of position[0] in the vehicle's joint list: a vehicle of more than 18 joints sends one message per 18 (unused slots NaN).</field>
      <field type="uint8_t" name="joint_count">Number of joints in the vehicle's joint list (0: a sender without this field, 18 joints).</field>
    </message>
    <message id="53201" name="DUALARM_TOOL_STATE">
      <description>Tool frame positions of both arms in base_link, and the selected arm.</description>
      <field type="uint32_t" name="time_boot_ms" units="ms">Timestamp (time since system boot).</field>
      <field type="float[3]" name="long_tool_m" units="m">long_arm_tool position x, y, z in base_link.</field>
      <field type="float[3]" name="short_tool_m" units="m">short_arm_tool position x, y, z in base_link.</field>
      <field type="uint8_t" name="selected_arm" enum="DUALARM_ARM">Arm the sticks move.</field>
      <extensions/>
      <field type="float[3]" name="tool3_m" units="m">The vehicle's third arm's tool position x, y, z in its root frame (NaN: no third arm).</field>
      <field type="float[3]" name="tool4_m" units="m">The vehicle's fourth arm's tool position (NaN: no fourth arm).</field>
    </message>
    <message id="53202" name="DUALARM_SAFETY_STATUS">
      <description>The supervisor's status of the latest tick.</description>
      <field type="uint32_t" name="time_boot_ms" units="ms">Timestamp (time since system boot).</field>
      <field type="uint32_t" name="active_codes" enum="DUALARM_SAFETY_CODE" display="bitmask">Active safety codes.</field>
      <field type="float[2]" name="min_distance_m" units="m">Minimum self-collision distance of the long, short arm (NaN: unknown).</field>
      <field type="float" name="threshold_m" units="m">Self-collision threshold.</field>
      <field type="float" name="input_age_s" units="s">Age of the latest operator input.</field>
      <field type="uint8_t[2]" name="wall_contacts" enum="DUALARM_WALL" display="bitmask">Walls touched by the long, short arm.</field>
      <field type="uint8_t[2]" name="collision_state" enum="DUALARM_COLLISION_STATE">Collision state of the long, short arm.</field>
      <field type="uint8_t" name="watchdog_ok">1: operator input fresh.</field>
      <field type="uint8_t" name="estop">1: e-stop active or latched.</field>
      <field type="uint8_t" name="deadman">1: deadman held.</field>
      <field type="char[40]" name="min_pair">Closest pair of the overall minimum distance, "linkA|linkB".</field>
      <extensions/>
      <field type="float[2]" name="min_distance34_m" units="m">Minimum self-collision distance of the vehicle's third, fourth arm (NaN: none).</field>
      <field type="uint8_t[2]" name="wall_contacts34" enum="DUALARM_WALL" display="bitmask">Walls touched by the third, fourth arm.</field>
      <field type="uint8_t[2]" name="collision_state34" enum="DUALARM_COLLISION_STATE">Collision state of the third, fourth arm.</field>
    </message>
    <message id="53203" name="DUALARM_SYSTEM_STATUS">
      <description>Planner progress and CAN health.</description>
      <field type="uint32_t" name="time_boot_ms" units="ms">Timestamp (time since system boot).</field>
      <field type="float" name="planner_progress">Progress of the running preset switch, 0..1.</field>
      <field type="float" name="can_bus_load">CAN bus load, 0..1.</field>
      <field type="uint32_t" name="can_error_frames">CAN error frames since start.</field>
      <field type="uint32_t" name="can_emcy_count">EMCY messages since start.</field>
      <field type="uint32_t" name="can_nodes_ok_mask" display="bitmask">Bit i: drive i of the configured node list is operational.</field>
      <field type="uint8_t" name="can_nodes_expected">Number of configured drives.</field>
      <field type="uint8_t" name="can_state" enum="DUALARM_CAN_STATE">CAN health.</field>
      <field type="uint8_t" name="planner_state" enum="DUALARM_PLANNER_STATE">Planner state.</field>
      <field type="uint8_t" name="planner_preset">Preset being switched to (DUALARM_PRESET or index).</field>
      <field type="uint8_t" name="planner_arm" enum="DUALARM_ARM">Arm(s) being switched.</field>
      <extensions/>
      <field type="uint32_t" name="can_joints_unreferenced_mask" display="bitmask">Bit i: joint i of DUALARM_JOINT_STATE has no position reference (absolute encoder invalid, or homing not done): the drives stay disabled until it is referenced (DUALARM_CMD_HOME).</field>
    </message>
    <message id="53204" name="DUALARM_ROBOT_INFO">
      <description>Names one arm, joint or preset of the vehicle, so that a ground station takes the robot's structure from the vehicle: streamed one item per telemetry period in turn, all of them at once on MAV_CMD_REQUEST_MESSAGE.</description>
      <field type="uint8_t" name="item" enum="DUALARM_ROBOT_ITEM">What is named.</field>
      <field type="uint8_t" name="index">Its index among the items of its kind (for a preset: among its arm's presets).</field>
      <field type="uint8_t" name="count">How many items of its kind there are (for a preset: its arm's presets).</field>
      <field type="uint8_t" name="arm">The arm a joint or preset belongs to (DUALARM_ARM index), 255: none (a base joint) or an arm itself.</field>
      <field type="char[32]" name="name">The item's name (SRDF group, URDF joint, preset).</field>
    </message>
  </messages>
</mavlink>
