//! The UDP socket's kernel side: its receive buffer (`SO_RCVBUF`) and the kernel's count of the
//! datagrams it dropped because that buffer was full.
//!
//! **Receive buffer.** `rcvbuf_bytes` asks for a receive buffer of that many bytes. Linux
//! doubles what `SO_RCVBUF` asks for (the other half is its own bookkeeping) and caps the
//! request at `net.core.rmem_max`, unless the process may raise it past that with
//! `SO_RCVBUFFORCE` (`CAP_NET_ADMIN`, e.g. root): so ingest tries `SO_RCVBUFFORCE` first, falls
//! back to `SO_RCVBUF`, and reports what the kernel granted (read back with `getsockopt`),
//! how, and the cap ([`RcvbufReport`]).
//!
//! **Drops.** A datagram that arrives while the receive buffer is full is dropped by the
//! kernel before ingest can read it, and counted per socket (`sk_drops`: the `drops` column of
//! `/proc/net/udp` and `/proc/net/udp6`, the line whose inode is the socket's). That count is
//! [`socket_drops`]: the kernel's figure, not a guess from sent minus received, and not the
//! host-wide `RcvbufErrors` of `/proc/net/snmp` that every other socket adds to.

use std::fmt;
use std::io;
use std::os::fd::{AsRawFd, BorrowedFd};

/// Where Linux keeps the largest `SO_RCVBUF` an unprivileged process may ask for.
pub const RMEM_MAX_PATH: &str = "/proc/sys/net/core/rmem_max";

/// How the receive buffer was set.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RcvbufHow {
    /// `SO_RCVBUFFORCE`: the request, past `net.core.rmem_max` if need be.
    Forced,
    /// `SO_RCVBUF` (`SO_RCVBUFFORCE` refused): the request capped at `net.core.rmem_max`.
    Capped,
    /// Both refused: the kernel's default stands.
    Refused,
}

/// What became of `rcvbuf_bytes`.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct RcvbufReport {
    /// Bytes asked for.
    pub requested: usize,
    /// Bytes the kernel reports (`getsockopt(SO_RCVBUF)`: twice what it accepted).
    pub granted: usize,
    /// How it was set.
    pub how: RcvbufHow,
    /// `net.core.rmem_max`, if readable.
    pub rmem_max: Option<usize>,
    /// The OS error of the refused option(s), if any.
    pub error: Option<String>,
}

impl fmt::Display for RcvbufReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "rcvbuf requested {} B, granted {} B (the kernel doubles the request)",
            self.requested, self.granted
        )?;
        let cap = self
            .rmem_max
            .map_or_else(|| "unknown".to_owned(), |m| m.to_string());
        match self.how {
            RcvbufHow::Forced => write!(f, " with SO_RCVBUFFORCE (rmem_max {cap} not applied)"),
            RcvbufHow::Capped => write!(
                f,
                " with SO_RCVBUF, capped at net.core.rmem_max = {cap} (SO_RCVBUFFORCE refused: {})",
                self.error.as_deref().unwrap_or("?")
            ),
            RcvbufHow::Refused => write!(
                f,
                ": refused ({}), the default stands",
                self.error.as_deref().unwrap_or("?")
            ),
        }
    }
}

fn set_int(fd: BorrowedFd<'_>, option: libc::c_int, value: libc::c_int) -> io::Result<()> {
    // SAFETY: `value` is a live c_int for the call and its size is passed; the fd is borrowed
    // from an open socket.
    let rc = unsafe {
        libc::setsockopt(
            fd.as_raw_fd(),
            libc::SOL_SOCKET,
            option,
            (&value as *const libc::c_int).cast(),
            std::mem::size_of::<libc::c_int>() as libc::socklen_t,
        )
    };
    if rc == 0 {
        Ok(())
    } else {
        Err(io::Error::last_os_error())
    }
}

/// The socket's receive buffer as the kernel reports it (`getsockopt(SO_RCVBUF)`), bytes.
pub fn receive_buffer(fd: BorrowedFd<'_>) -> io::Result<usize> {
    let mut value: libc::c_int = 0;
    let mut len = std::mem::size_of::<libc::c_int>() as libc::socklen_t;
    // SAFETY: `value` and `len` are live for the call; the kernel writes at most `len` bytes.
    let rc = unsafe {
        libc::getsockopt(
            fd.as_raw_fd(),
            libc::SOL_SOCKET,
            libc::SO_RCVBUF,
            (&mut value as *mut libc::c_int).cast(),
            &mut len,
        )
    };
    if rc == 0 {
        Ok(usize::try_from(value).unwrap_or(0))
    } else {
        Err(io::Error::last_os_error())
    }
}

/// `net.core.rmem_max`, if readable.
pub fn rmem_max() -> Option<usize> {
    std::fs::read_to_string(RMEM_MAX_PATH)
        .ok()?
        .trim()
        .parse()
        .ok()
}

/// Asks for a receive buffer of `bytes` (see the module doc): `SO_RCVBUFFORCE`, else
/// `SO_RCVBUF`; reports what the kernel granted. Never fails: a refusal is in the report.
pub fn set_receive_buffer(fd: BorrowedFd<'_>, bytes: usize) -> RcvbufReport {
    let value = libc::c_int::try_from(bytes).unwrap_or(libc::c_int::MAX);
    let (how, error) = match set_int(fd, libc::SO_RCVBUFFORCE, value) {
        Ok(()) => (RcvbufHow::Forced, None),
        Err(forced) => match set_int(fd, libc::SO_RCVBUF, value) {
            Ok(()) => (RcvbufHow::Capped, Some(forced.to_string())),
            Err(plain) => (RcvbufHow::Refused, Some(format!("{forced}; {plain}"))),
        },
    };
    RcvbufReport {
        requested: bytes,
        granted: receive_buffer(fd).unwrap_or(0),
        how,
        rmem_max: rmem_max(),
        error,
    }
}

/// The socket's inode (what `/proc/net/udp` names it by).
fn inode(fd: BorrowedFd<'_>) -> io::Result<u64> {
    // SAFETY: `stat` is plain data written by fstat; the fd is open.
    let mut st: libc::stat = unsafe { std::mem::zeroed() };
    // SAFETY: `st` is a live, writable stat buffer for the call.
    if unsafe { libc::fstat(fd.as_raw_fd(), &mut st) } != 0 {
        return Err(io::Error::last_os_error());
    }
    Ok(st.st_ino)
}

/// The `drops` of the line of a `/proc/net/udp`-format table whose inode is `inode`.
pub fn drops_in_table(table: &str, inode: u64) -> Option<u64> {
    table.lines().skip(1).find_map(|line| {
        let cols: Vec<&str> = line.split_whitespace().collect();
        // sl local rem st tx:rx tr:when retrnsmt uid timeout inode ref pointer drops
        let found: u64 = cols.get(9)?.parse().ok()?;
        (found == inode).then(|| cols.get(12)?.parse().ok())?
    })
}

/// Datagrams the kernel dropped on this socket because its receive buffer was full (see the
/// module doc); an error when the socket is in neither table.
pub fn socket_drops(fd: BorrowedFd<'_>) -> io::Result<u64> {
    let inode = inode(fd)?;
    for path in ["/proc/net/udp", "/proc/net/udp6"] {
        if let Ok(table) = std::fs::read_to_string(path) {
            if let Some(drops) = drops_in_table(&table, inode) {
                return Ok(drops);
            }
        }
    }
    Err(io::Error::new(
        io::ErrorKind::NotFound,
        format!("socket inode {inode} is in neither /proc/net/udp nor /proc/net/udp6"),
    ))
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // Tests may unwrap (shop rule).
mod tests {
    use super::*;
    use std::net::UdpSocket;
    use std::os::fd::AsFd;

    #[test]
    fn the_receive_buffer_granted_is_read_back_and_a_fresh_socket_has_no_drops() {
        let socket = UdpSocket::bind("127.0.0.1:0").unwrap();
        let report = set_receive_buffer(socket.as_fd(), 1 << 20);
        assert_eq!(report.requested, 1 << 20);
        assert_ne!(report.how, RcvbufHow::Refused, "{report}");
        // Forced: exactly twice the request; capped: twice the cap at most.
        assert!(
            report.granted > 212_992 || report.how == RcvbufHow::Capped,
            "{report}"
        );
        assert_eq!(socket_drops(socket.as_fd()).unwrap(), 0);
    }

    #[test]
    fn a_full_receive_buffer_drops_are_the_kernels_count() {
        let socket = UdpSocket::bind("127.0.0.1:0").unwrap();
        // The smallest buffer the kernel allows (it raises tiny requests to its minimum).
        let _ = set_receive_buffer(socket.as_fd(), 1);
        let to = socket.local_addr().unwrap();
        let sender = UdpSocket::bind("127.0.0.1:0").unwrap();
        let datagram = [0u8; 1024];
        for _ in 0..200 {
            sender.send_to(&datagram, to).unwrap();
        }
        let drops = socket_drops(socket.as_fd()).unwrap();
        assert!(
            drops > 0,
            "200 datagrams into a minimal buffer, none dropped?"
        );
        let mut buf = [0u8; 2048];
        socket.set_nonblocking(true).unwrap();
        let mut read = 0u64;
        while socket.recv_from(&mut buf).is_ok() {
            read += 1;
        }
        assert_eq!(read + drops, 200, "read {read}, dropped {drops}");
    }

    #[test]
    fn the_drops_column_is_read_from_the_line_of_the_inode() {
        let table = "   sl  local_address rem_address   st tx_queue rx_queue tr tm->when retrnsmt   uid  timeout inode ref pointer drops\n\
            \x20 12: 0100007F:C351 00000000:0000 07 00000000:00000000 00:00000000 00000000     0        0 4242 2 0000000000000000 17\n\
            \x20 13: 0100007F:C352 00000000:0000 07 00000000:00000000 00:00000000 00000000     0        0 99 2 0000000000000000 3\n";
        assert_eq!(drops_in_table(table, 4242), Some(17));
        assert_eq!(drops_in_table(table, 99), Some(3));
        assert_eq!(drops_in_table(table, 7), None);
    }
}
