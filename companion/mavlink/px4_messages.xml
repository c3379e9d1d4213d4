<?xml version="1.0"?>
<mavlink>
  <!-- Messages PX4 v1.17 sends on its offboard link that pymavlink 2.4.50's dialects do not define.
       Field names, types and order as MAVLink's common/development definitions at PX4's pinned mavlink
       submodule; checked against PX4's own frames: each message's CRC_EXTRA (computed by mavgen from
       these fields) is the one that makes the CRC of every frame PX4 v1.17 / v1.13.3 SITL sent valid
       (tests/test_transport.py). companion/mavlink/px4_messages.py is generated from this file:
         cd companion/mavlink; python -m pymavlink.tools.mavgen (options: lang Python3,
         wire-protocol 2.0, output px4_messages.py) px4_messages.xml -->
  <version>3</version>
  <dialect>0</dialect>
  <messages>
    <message id="8" name="LINK_NODE_STATUS">
      <description>Status generated in each node in the communication chain and injected into MAVLink stream.</description>
      <field type="uint64_t" name="timestamp" units="ms">Timestamp (time since system boot).</field>
      <field type="uint8_t" name="tx_buf" units="%">Remaining free transmit buffer space</field>
      <field type="uint8_t" name="rx_buf" units="%">Remaining free receive buffer space</field>
      <field type="uint32_t" name="tx_rate" units="bytes/s">Transmit rate</field>
      <field type="uint32_t" name="rx_rate" units="bytes/s">Receive rate</field>
      <field type="uint16_t" name="rx_parse_err" units="bytes">Number of bytes that could not be parsed correctly.</field>
      <field type="uint16_t" name="tx_overflows" units="bytes">Transmit buffer overflows.</field>
      <field type="uint16_t" name="rx_overflows" units="bytes">Receive buffer overflows.</field>
      <field type="uint32_t" name="messages_sent">Messages sent</field>
      <field type="uint32_t" name="messages_received">Messages received (estimated from counting seq)</field>
      <field type="uint32_t" name="messages_lost">Messages lost (estimated from counting seq)</field>
    </message>
    <message id="290" name="ESC_INFO">
      <description>ESC information for lower rate streaming.</description>
      <field type="uint8_t" name="index">Index of the first ESC in this message.</field>
      <field type="uint64_t" name="time_usec" units="us">Timestamp.</field>
      <field type="uint16_t" name="counter">Counter of data packets received.</field>
      <field type="uint8_t" name="count">Total number of ESCs in all messages of this type.</field>
      <field type="uint8_t" name="connection_type">Connection type protocol for all ESC.</field>
      <field type="uint8_t" name="info">Information regarding online/offline status of each ESC.</field>
      <field type="uint16_t[4]" name="failure_flags">Bitmap of ESC failure flags.</field>
      <field type="uint32_t[4]" name="error_count">Number of reported errors by each ESC since boot.</field>
      <field type="int16_t[4]" name="temperature" units="cdegC">Temperature of each ESC.</field>
    </message>
    <message id="291" name="ESC_STATUS">
      <description>ESC information for higher rate streaming.</description>
      <field type="uint8_t" name="index">Index of the first ESC in this message.</field>
      <field type="uint64_t" name="time_usec" units="us">Timestamp.</field>
      <field type="int32_t[4]" name="rpm" units="rpm">Reported motor RPM from each ESC (negative for reverse rotation).</field>
      <field type="float[4]" name="voltage" units="V">Voltage measured from each ESC.</field>
      <field type="float[4]" name="current" units="A">Current measured from each ESC.</field>
    </message>
    <message id="380" name="TIME_ESTIMATE_TO_TARGET">
      <description>Time/duration estimates for various events and actions given the current vehicle state and position.</description>
      <field type="int32_t" name="safe_return" units="s">Estimated time to complete the vehicle's configured "safe return" action from its current position, or -1.</field>
      <field type="int32_t" name="land" units="s">Estimated time for vehicle to complete the LAND action from its current position, or -1.</field>
      <field type="int32_t" name="mission_next_item" units="s">Estimated time for reaching/completing the currently active mission item, or -1.</field>
      <field type="int32_t" name="mission_end" units="s">Estimated time for completing the current mission, or -1.</field>
      <field type="int32_t" name="commanded_action" units="s">Estimated time for completing the current commanded action, or -1.</field>
    </message>
    <message id="410" name="EVENT">
      <description>Event message (libevents).</description>
      <field type="uint8_t" name="destination_component">Component ID</field>
      <field type="uint8_t" name="destination_system">System ID</field>
      <field type="uint32_t" name="id">Event ID (as defined in the component metadata)</field>
      <field type="uint32_t" name="event_time_boot_ms" units="ms">Timestamp (time since system boot when the event happened).</field>
      <field type="uint16_t" name="sequence">Sequence number.</field>
      <field type="uint8_t" name="log_levels">Log levels: 4 bits MSB: internal, 4 bits LSB: external.</field>
      <field type="uint8_t[40]" name="arguments">Arguments (depend on event ID).</field>
    </message>
    <message id="411" name="CURRENT_EVENT_SEQUENCE">
      <description>Regular broadcast for the current latest event sequence number for a component.</description>
      <field type="uint16_t" name="sequence">Sequence number.</field>
      <field type="uint8_t" name="flags">Flag bitset.</field>
    </message>
  </messages>
</mavlink>
