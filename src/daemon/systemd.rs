//! The systemd notification protocol (sd_notify): datagrams to `$NOTIFY_SOCKET` saying
//! READY, STATUS and WATCHDOG. Without the variable (not under systemd) nothing is sent.

use std::os::unix::net::UnixDatagram;

/// Sends one notification; errors are ignored (systemd may not be listening).
pub(super) fn notify(state: &str) {
    let Some(path) = std::env::var_os("NOTIFY_SOCKET") else { return };
    let Ok(sock) = UnixDatagram::unbound() else { return };
    let p = path.to_string_lossy().to_string();
    if let Some(abstract_name) = p.strip_prefix('@') {
        #[cfg(target_os = "linux")]
        {
            use std::os::linux::net::SocketAddrExt;
            if let Ok(addr) = std::os::unix::net::SocketAddr::from_abstract_name(abstract_name.as_bytes()) {
                let _ = sock.send_to_addr(state.as_bytes(), &addr);
            }
        }
    } else {
        let _ = sock.send_to(state.as_bytes(), &p);
    }
}

/// Half the watchdog interval systemd asked for, if it asked.
pub(super) fn watchdog_interval() -> Option<std::time::Duration> {
    let us: u64 = std::env::var("WATCHDOG_USEC").ok()?.parse().ok()?;
    Some(std::time::Duration::from_micros(us / 2))
}
