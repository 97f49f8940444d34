//! Fuzz target: any bytes through the VRPN message decoder, message after message as a TCP
//! stream is cut: never a panic, never a read past the input, and every step consumes bytes.
#![no_main]

use libfuzzer_sys::fuzz_target;
use onav_wire::vrpn::{self, MessageBody, PosQuat};

fuzz_target!(|data: &[u8]| {
    let _ = vrpn::check_cookie(data);
    let mut rest = data;
    while !rest.is_empty() {
        match vrpn::decode(rest) {
            Ok((message, used)) => {
                assert!(used > 0 && used <= rest.len());
                if let MessageBody::User { payload, .. } = message.body {
                    if let Ok(report) = PosQuat::decode(payload) {
                        assert!(report
                            .pos
                            .iter()
                            .chain(&report.quat_xyzw)
                            .all(|v| v.is_finite()));
                    }
                }
                rest = &rest[used..];
            }
            Err(_) => break,
        }
    }
});
