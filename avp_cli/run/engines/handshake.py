"""Dask addresses: their form (`check_address`, `local_workers`), and whether what answers at one is a Dask
scheduler, every wait bounded (`handshake_problem`).

`distributed.Client` reads a scheduler's handshake with no timeout: a port that accepts and stays silent keeps
it waiting for ever, and an HTTP server's bytes end in a MemoryError. This reads the handshake the same way
first, bounded, so that `avp_cli.run.engines.dask.connect` refuses such an address by name. Imports dask when
called only.
"""

from __future__ import annotations

import re
import time

from avp_cli.errors import UserError

LOCAL_PREFIX = "local:"
CONNECT_RETRY_S = 0.2  # between attempts to connect (a scheduler that is starting)


def local_workers(address: str) -> int | None:
    """N of ``local:N`` (checked: a whole number ≥ 1), None for a scheduler address."""
    if not address.startswith(LOCAL_PREFIX):
        return None
    text = address[len(LOCAL_PREFIX) :]
    if not text.isdigit() or int(text) < 1:
        raise UserError(f"--scheduler {address}: local:N needs a whole number N ≥ 1 of worker processes (e.g. local:2)")
    return int(text)


def check_address(address: str) -> None:
    """Refuse an address that is neither ``local:N`` nor ``[protocol://]host:port`` (no connection made)."""
    if local_workers(address) is not None:
        return
    rest = address.split("://", 1)[1] if "://" in address else address
    host, _, port = rest.rpartition(":")
    if not host or not port.isdigit() or not 0 < int(port) < 65536 or any(c.isspace() for c in address):
        raise UserError(
            f"--scheduler {address}: give a Dask scheduler address such as tcp://10.0.0.5:8786, or "
            f"local:N to start N worker processes on this machine"
        )


def handshake_problem(address: str, connect_s: float, answer_s: float) -> str | None:
    """Connect to `address` and read its Dask handshake as `distributed.Client` does first, but with every wait
    bounded: `connect_s` seconds to connect, `answer_s` for the answer (distributed waits for ever on
    a port that accepts and stays silent). What is wrong with the answer ("no answer within 5 s"), None for a
    Dask handshake. Raises OSError when nothing accepts there (refused, no route, too slow), ValueError for a
    protocol Dask does not know."""
    import asyncio

    from distributed.comm import parse_address
    from distributed.comm.registry import get_backend
    from distributed.security import Security

    scheme, location = parse_address(address)
    connector = get_backend(scheme).get_connector()
    args = Security().get_connection_args("client")

    async def answer():
        deadline = time.monotonic() + connect_s
        while True:  # retried until the deadline, as distributed does (a scheduler that is starting)
            try:
                left = max(0.01, deadline - time.monotonic())
                comm = await asyncio.wait_for(connector.connect(location, deserialize=False, **args), left)
                break
            except OSError as exc:  # TimeoutError included
                if time.monotonic() + CONNECT_RETRY_S >= deadline:
                    why = re.sub(r"^in <[^>]*>: ", "", str(exc)) or "timed out"
                    raise OSError(f"no connection within {connect_s:g} s: {why}") from None
                await asyncio.sleep(CONNECT_RETRY_S)
        try:
            await asyncio.wait_for(comm.write(comm.handshake_info()), answer_s)
            got = await asyncio.wait_for(comm.read(), answer_s)
        except TimeoutError:
            return f"no answer within {answer_s:g} s"
        except OSError:  # CommClosedError
            return "it closed the connection without answering"
        except Exception:  # bytes that are not Dask's messages (an HTTP server's, say)
            return "its answer is not Dask's protocol"
        finally:
            comm.abort()
        return None if isinstance(got, dict) and "pickle-protocol" in got else "its answer is not Dask's handshake"

    return asyncio.run(answer())
