//! Decodes a candump log (from the recorder, `candump -L`, or python-can)
//! with this protocol and prints one line per frame:
//! `cargo run -p can-io --example decode_log -- run.log`.

use can_io::candump::Reader;
use can_io::{decode, Addresses, Rx};
use std::io::BufReader;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let path = std::env::args().nth(1).ok_or("usage: decode_log FILE")?;
    let addrs = Addresses::DEFAULT;
    for entry in Reader::new(BufReader::new(std::fs::File::open(path)?)) {
        let e = entry?;
        let t = e.received.at.as_micros() as f64 / 1e6;
        match e.received.rx {
            Rx::Frame(f) => match decode(&f, &addrs) {
                Ok(m) => println!("{t:.6} {} {m:?}", e.iface),
                Err(err) => println!("{t:.6} {} {f:?} rejected: {err}", e.iface),
            },
            Rx::Bus(ev) => println!("{t:.6} {} bus event {ev:?}", e.iface),
        }
    }
    Ok(())
}
