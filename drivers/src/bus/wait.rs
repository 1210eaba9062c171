//! Sleeping until a socket has data: `ppoll(2)` with a nanosecond timeout.
//!
//! `poll(2)` takes whole milliseconds, so every wait shorter than 1 ms (all of a
//! 1 kHz loop's reply waits: the TPDOs come within a few hundred µs of the SYNC)
//! would become `poll(…, 0)` and the caller would spin on the CPU until the frames
//! came. `ppoll` takes a `timespec`, so the thread sleeps for exactly the time
//! asked and is woken by the first frame.

use crate::time::Duration;
use std::io;
use std::os::fd::{AsRawFd, BorrowedFd};

/// Wait until `fd` is readable (or reports an error or hang-up, which the next
/// read returns) or `timeout` has passed: true when it is readable. A signal that
/// interrupts the wait resumes it for the time that is left.
pub fn readable(fd: BorrowedFd<'_>, timeout: Duration) -> io::Result<bool> {
    let deadline = std::time::Instant::now() + std::time::Duration::from(timeout);
    let mut left = timeout;
    loop {
        let ns = left.as_nanos();
        let ts = libc::timespec { tv_sec: (ns / 1_000_000_000) as _, tv_nsec: (ns % 1_000_000_000) as _ };
        let mut p = libc::pollfd { fd: fd.as_raw_fd(), events: libc::POLLIN, revents: 0 };
        // SAFETY: one valid pollfd for a borrowed (open) fd, a valid timespec, no
        // signal mask (null: the thread's own is kept).
        let r = unsafe { libc::ppoll(&mut p, 1, &ts, std::ptr::null()) };
        match r {
            0 => return Ok(false),
            n if n > 0 => return Ok(true),
            _ => {
                let e = io::Error::last_os_error();
                if e.kind() != io::ErrorKind::Interrupted {
                    return Err(e);
                }
                let now = std::time::Instant::now();
                if now >= deadline {
                    return Ok(false);
                }
                left = Duration::from(deadline - now);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::os::fd::{AsFd, FromRawFd, OwnedFd};

    fn pair() -> (OwnedFd, OwnedFd) {
        let mut fds = [0; 2];
        // SAFETY: socketpair writes two fds into the array on success.
        let r =
            unsafe { libc::socketpair(libc::AF_UNIX, libc::SOCK_SEQPACKET | libc::SOCK_CLOEXEC, 0, fds.as_mut_ptr()) };
        assert_eq!(r, 0, "socketpair: {}", io::Error::last_os_error());
        // SAFETY: both fds are new and owned by nobody else.
        unsafe { (OwnedFd::from_raw_fd(fds[0]), OwnedFd::from_raw_fd(fds[1])) }
    }

    /// A sub-millisecond wait with nothing to read really waits: poll(2) with the
    /// timeout in whole milliseconds would have returned at once.
    #[test]
    fn a_short_wait_sleeps_its_whole_time() {
        let (a, _b) = pair();
        for us in [50u64, 300, 900] {
            let t = std::time::Instant::now();
            assert!(!readable(a.as_fd(), Duration::from_micros(us)).unwrap());
            let took = t.elapsed();
            assert!(took >= std::time::Duration::from_micros(us), "waited {took:?} of {us} µs");
        }
        assert!(!readable(a.as_fd(), Duration::ZERO).unwrap());
    }

    #[test]
    fn data_or_a_hang_up_wakes_the_wait() {
        let (a, b) = pair();
        let t = std::thread::spawn(move || {
            std::thread::sleep(std::time::Duration::from_millis(2));
            // SAFETY: one byte from a valid buffer to an open fd.
            unsafe { libc::write(b.as_raw_fd(), [7u8].as_ptr().cast(), 1) };
            b
        });
        assert!(readable(a.as_fd(), Duration::from_millis(5000)).unwrap());
        drop(t.join().unwrap());
        // Peer gone: readable (the read then says so), not a timeout.
        let (c, d) = pair();
        drop(d);
        assert!(readable(c.as_fd(), Duration::from_millis(5000)).unwrap());
    }
}
