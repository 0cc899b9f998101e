//! The firmware bridge's codec on arbitrary bytes: decode may refuse them
//! but never panics, and whatever it accepts re-encodes to the very same
//! bytes (so no two datagrams mean the same message, and nothing decodes
//! that the encoder could not have sent).
#![no_main]

use libfuzzer_sys::fuzz_target;
use tactile_firmware_bridge::accept::Acceptor;
use tactile_firmware_bridge::wire::{MAX_MESSAGE_LEN, Message};

fuzz_target!(|data: &[u8]| {
    if let Ok(m) = Message::decode(data) {
        let mut buf = [0u8; MAX_MESSAGE_LEN];
        let n = m.encode(&mut buf).expect("a decoded message encodes");
        assert_eq!(&buf[..n], data);
        // The acceptance rules take any header without panicking.
        let mut a = Acceptor::new(25_000_000);
        let _ = a.accept(&m.header, u64::from_le_bytes([data[0]; 8]), true, true);
        let _ = a.accept(&m.header, m.header.timestamp_ns, false, true);
    }
});
