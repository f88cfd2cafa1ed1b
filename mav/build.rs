//! Generates the project's MAVLink dialect (`mavlink/rcaapf.xml`: the GBS radio messages) with
//! mavlink-bindgen. The common dialect comes prebuilt from the `mavlink` crate.

fn main() {
    let out = match std::env::var("OUT_DIR") {
        Ok(o) => o,
        Err(e) => panic!("OUT_DIR not set by cargo: {e}"),
    };
    let xml = std::path::PathBuf::from("mavlink/rcaapf.xml");
    match mavlink_bindgen::generate(mavlink_bindgen::XmlDefinitions::Files(vec![xml]), &out) {
        Ok(result) => mavlink_bindgen::emit_cargo_build_messages(&result),
        Err(e) => panic!("mavlink/rcaapf.xml: {e}"),
    }
    // The generated file opens with inner attributes, which `include!` cannot take at the top
    // level: wrap it in an inline module, where they are allowed.
    let dir = std::path::Path::new(&out);
    let code = match std::fs::read_to_string(dir.join("rcaapf.rs")) {
        Ok(c) => c,
        Err(e) => panic!("generated rcaapf.rs: {e}"),
    };
    if let Err(e) = std::fs::write(dir.join("rcaapf_wrapped.rs"), format!("pub mod generated {{\n#![allow(unexpected_cfgs, unused_imports, non_camel_case_types, clippy::all)]\n{code}\n}}\n")) {
        panic!("writing rcaapf_wrapped.rs: {e}");
    }
    println!("cargo:rerun-if-changed=mavlink/rcaapf.xml");
}
