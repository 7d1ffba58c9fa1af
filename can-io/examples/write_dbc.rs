//! Regenerates `config/excavator.dbc` from the signal tables.
//!
//! `cargo run -p can-io --example write_dbc` (writes the file),
//! `cargo run -p can-io --example write_dbc -- -` (prints it), or
//! `cargo run -p can-io --example write_dbc -- --markdown` (prints the
//! README's signal reference).

use std::path::Path;

fn main() -> std::io::Result<()> {
    let text = can_io::dbc::render(&can_io::Addresses::DEFAULT);
    if std::env::args().nth(1).as_deref() == Some("--markdown") {
        print!(
            "{}",
            can_io::dbc::render_markdown(&can_io::Addresses::DEFAULT)
        );
        return Ok(());
    }
    if std::env::args().nth(1).as_deref() == Some("-") {
        print!("{text}");
        return Ok(());
    }
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/excavator.dbc");
    std::fs::write(&path, text)?;
    println!("wrote {}", path.display());
    Ok(())
}
