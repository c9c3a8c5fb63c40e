//! `od-dump FILE [--device N]`: print what sead-od reads from a device description.

use std::path::Path;
use std::process::ExitCode;

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let mut file = None;
    let mut device = 0usize;
    let mut it = args.iter();
    while let Some(a) = it.next() {
        match a.as_str() {
            "--device" => match it.next().and_then(|n| n.parse().ok()) {
                Some(n) => device = n,
                None => return usage("--device needs a number"),
            },
            f if file.is_none() => file = Some(f.to_owned()),
            other => return usage(&format!("unexpected argument {other}")),
        }
    }
    let Some(file) = file else {
        return usage("no file given");
    };
    match run(Path::new(&file), device) {
        Ok(text) => {
            print!("{text}");
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("od-dump: {e}");
            ExitCode::FAILURE
        }
    }
}

fn run(path: &Path, device: usize) -> Result<String, sead_od::Error> {
    let name = path.display().to_string();
    let is_xml = path
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("xml"));
    if is_xml {
        let f = sead_od::esi::read(path)?;
        let d = f.device(device, &name)?;
        Ok(format!(
            "{} device(s) in the file; device {device}:\n{}",
            f.devices.len(),
            sead_od::dump::render_esi(d)
        ))
    } else {
        let od = sead_od::eds::read(path)?;
        Ok(sead_od::dump::render_canopen(&od, &name))
    }
}

fn usage(why: &str) -> ExitCode {
    eprintln!("od-dump: {why}\nusage: od-dump FILE [--device N]   (FILE: .eds, .dcf or ESI .xml)");
    ExitCode::from(2)
}
