"""asyncio MAVLink client: transport, vehicle link, offboard flight sequence, output levels."""
