//! UDP addresses shared by the vehicle's links and the companion's connection.

use std::net::{IpAddr, Ipv4Addr, Ipv6Addr};

/// The local address a `udpout` link to `remote` binds: the loopback when the remote is on
/// the loopback (nothing off the machine can reach the link), else every interface of the
/// remote's family (the datagrams must leave the machine).
pub fn local_for(remote: IpAddr) -> IpAddr {
    match remote {
        IpAddr::V4(a) if a.is_loopback() => IpAddr::V4(Ipv4Addr::LOCALHOST),
        IpAddr::V6(a) if a.is_loopback() => IpAddr::V6(Ipv6Addr::LOCALHOST),
        IpAddr::V4(_) => IpAddr::V4(Ipv4Addr::UNSPECIFIED),
        IpAddr::V6(_) => IpAddr::V6(Ipv6Addr::UNSPECIFIED),
    }
}
