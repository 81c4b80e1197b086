"""transport.links: a listen address in use is found and named (exit 2); other session
failures are not taken for it."""

from __future__ import annotations

import socket

from transport.links import listen_in_use, open_error


def test_a_held_port_is_found_and_free_or_any_ports_are_not() -> None:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        (issue,) = listen_in_use([f"tcp/127.0.0.1:{port}", "tcp/127.0.0.1:0",
                                  "udp/127.0.0.1:9", f"tls/127.0.0.1:{port}x"])
        assert issue.where == "--listen" and f"tcp/127.0.0.1:{port}: the address is in use" \
            in issue.message
    assert listen_in_use([f"tcp/127.0.0.1:{port}"]) == []  # closed again


def test_zenohs_error_for_an_address_in_use_names_the_endpoint() -> None:
    text = ("Can not create a new TCP listener bound to tcp/127.0.0.1:4100: [127.0.0.1:4100:"
            " Address already in use (os error 98) at tcp.rs:61.]")
    err = open_error(RuntimeError(text), ["tcp/127.0.0.1:4200", "tcp/127.0.0.1:4100"])
    assert err is not None and [i.message.split(":")[0:3] for i in err.issues] == \
        [["tcp/127.0.0.1", "4100", " the address is in use (another process listens there)"]]
    assert open_error(RuntimeError("Unable to connect to any of [tcp/1.2.3.4:5]"),
                      ["tcp/127.0.0.1:0"]) is None
