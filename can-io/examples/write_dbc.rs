//! Regenerates `config/excavator.dbc` from the signal tables.
//!
//! `cargo run -p can-io --example write_dbc` (writes the file) or
//! `cargo run -p can-io --example write_dbc -- -` (prints it).

use std::path::Path;

fn main() -> std::io::Result<()> {
    let text = can_io::dbc::render(&can_io::Addresses::DEFAULT);
    if std::env::args().nth(1).as_deref() == Some("-") {
        print!("{text}");
        return Ok(());
    }
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/excavator.dbc");
    std::fs::write(&path, text)?;
    println!("wrote {}", path.display());
    Ok(())
}
