"""Helpers shared by the tests that drive real MAVSDK-Python (mavsdk >= 4, mavsdk.asyncio)."""
import asyncio


async def first(gen, predicate, timeout_s):
    """The first item of MAVSDK's telemetry stream ``gen`` that satisfies ``predicate`` (within ``timeout_s``)."""
    async def inner():
        async for item in gen:
            if predicate(item):
                return item
    try:
        return await asyncio.wait_for(inner(), timeout_s)
    finally:
        await gen.aclose()
