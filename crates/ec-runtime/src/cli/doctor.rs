//! `ec doctor`: checks the machine and the environment, says what is wrong and how to fix it.

use std::process::{Command, ExitCode};

use ec_control::RobotModel;
use ec_rig::env;

#[derive(Debug, clap::Args)]
#[command(after_help = "Example:\n  ec doctor        # exit status 0 when everything is in order")]
pub struct Args {
    /// Print the checks as one JSON object.
    #[arg(long)]
    json: bool,
}

#[derive(serde::Serialize)]
struct Check {
    name: &'static str,
    ok: bool,
    detail: String,
    /// How to fix it, when not ok.
    fix: Option<String>,
}

/// Printed by the venv's Python as one JSON object.
const PYTHON_PROBE: &str = r#"
import json, os, sys
os.environ.setdefault("MUJOCO_GL", "egl")  # before mujoco is imported
from importlib.metadata import version, PackageNotFoundError
out = {"python": sys.version.split()[0], "packages": {}, "errors": {}}
for name in ["mujoco", "iceoryx2", "numpy", "mcap", "opencv-python-headless", "torch", "torchvision"]:
    try:
        out["packages"][name] = version(name)
    except PackageNotFoundError:
        out["packages"][name] = None
try:
    import ec_perception.sim.world as w
    out["ec_perception"] = True
except Exception as e:
    out["ec_perception"] = False
    out["errors"]["ec_perception"] = repr(e)
try:
    import mujoco
    m = mujoco.MjModel.from_xml_string("<mujoco><worldbody><light pos='0 0 1'/><geom size='.1'/></worldbody></mujoco>")
    r = mujoco.Renderer(m, 24, 32)
    r.update_scene(mujoco.MjData(m))
    img = r.render()
    r.close()
    out["gl"] = {"backend": os.environ["MUJOCO_GL"], "ok": bool(img.shape == (24, 32, 3))}
except Exception as e:
    out["gl"] = {"backend": os.environ.get("MUJOCO_GL"), "ok": False, "error": repr(e)}
print(json.dumps(out))
"#;

/// Pinned versions (requirements.txt); torch is needed only from the detector on.
const PINS: &[(&str, &str, bool)] = &[
    ("mujoco", "4.0.1", true),
    ("iceoryx2", env::ICEORYX2_VERSION, true),
    ("mcap", "1.6.0", true),
    ("opencv-python-headless", "5.1.0.95", false),
    ("torch", "2.15.0", false),
    ("torchvision", "0.29.2", false),
];

pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    let mut checks = Vec::new();
    let urdf = env::default_urdf();
    checks.push(match RobotModel::from_urdf_file(&urdf, "panda_hand_tcp") {
        Ok(model) => Check { name: "urdf", ok: true, detail: format!("{} ({} frames)", urdf.display(), model.frame_names().len()), fix: None },
        Err(e) => Check { name: "urdf", ok: false, detail: e.to_string(), fix: Some("restore assets/robots/panda/panda.urdf from git".into()) },
    });

    let shm = std::path::Path::new("/dev/shm");
    checks.push(match std::fs::metadata(shm) {
        Ok(m) if m.is_dir() => {
            let probe = shm.join(format!("ec-doctor-{}", std::process::id()));
            let writable = std::fs::write(&probe, b"x").is_ok();
            let _ = std::fs::remove_file(&probe);
            Check {
                name: "/dev/shm",
                ok: writable,
                detail: if writable { "writable".into() } else { "not writable".into() },
                fix: (!writable).then(|| "iceoryx2 needs a writable /dev/shm (docker: --shm-size=1g)".into()),
            }
        }
        _ => Check { name: "/dev/shm", ok: false, detail: "missing".into(), fix: Some("mount a tmpfs at /dev/shm".into()) },
    });

    let font = std::env::var_os("EC_FONT").map(std::path::PathBuf::from).unwrap_or_else(|| "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf".into());
    let font_ok = font.is_file();
    checks.push(Check {
        name: "plot font",
        ok: font_ok,
        detail: format!("{}{}", font.display(), if font_ok { "" } else { " missing (ec demo plot needs it)" }),
        fix: (!font_ok).then(|| "apt-get install fonts-dejavu-core, or set EC_FONT to a .ttf file".into()),
    });

    let python = env::python();
    let probe = if python.exists() {
        Command::new(&python)
            .args(["-c", PYTHON_PROBE])
            .env("PYTHONPATH", env::perception_package_dir())
            .output()
            .ok()
            .filter(|o| o.status.success())
            .and_then(|o| serde_json::from_slice::<serde_json::Value>(&o.stdout).ok())
    } else {
        None
    };
    checks.push(Check {
        name: "venv",
        ok: probe.is_some(),
        detail: match &probe {
            Some(p) => format!("{} (Python {})", python.display(), p["python"].as_str().unwrap_or("?")),
            None if python.exists() => format!("{} does not run the probe", python.display()),
            None => format!("{} not found", python.display()),
        },
        fix: probe.is_none().then(|| env::SETUP_HINT.to_string()),
    });
    if let Some(probe) = &probe {
        for &(name, pin, required) in PINS {
            let have = probe["packages"][name].as_str();
            let ok = have == Some(pin) || (!required && have.is_none());
            let detail = match (have, name) {
                (Some(v), "iceoryx2") => format!("{v} (Rust crate {})", env::ICEORYX2_VERSION),
                (Some(v), _) => v.to_string(),
                (None, _) => "not installed".into(),
            };
            checks.push(Check {
                name: leak(format!("package {name}")),
                ok,
                detail: if !required && have.is_none() { format!("{detail} (needed later, for the detector)") } else { detail },
                fix: (!ok).then(|| format!(".venv/bin/pip install {name}=={pin}  (or ./scripts/setup.sh)")),
            });
        }
        let perception = probe["ec_perception"].as_bool().unwrap_or(false);
        checks.push(Check {
            name: "ec_perception",
            ok: perception,
            detail: if perception { "importable".into() } else { probe["errors"]["ec_perception"].as_str().unwrap_or("").to_string() },
            fix: (!perception).then(|| ".venv/bin/pip install -e py/perception".into()),
        });
        let gl_ok = probe["gl"]["ok"].as_bool().unwrap_or(false);
        checks.push(Check {
            name: "offscreen GL",
            ok: gl_ok,
            detail: format!(
                "MUJOCO_GL={} {}",
                probe["gl"]["backend"].as_str().unwrap_or("?"),
                probe["gl"]["error"].as_str().unwrap_or(if gl_ok { "renders" } else { "" })
            ),
            fix: (!gl_ok).then(|| "apt-get install libegl1 libegl-mesa0 libgl1-mesa-dri libgles2 (or libosmesa6 with MUJOCO_GL=osmesa)".into()),
        });
    }

    let all_ok = checks.iter().all(|c| c.ok);
    if args.json {
        println!("{}", serde_json::json!({"ok": all_ok, "checks": checks}));
    } else {
        for c in &checks {
            println!("{} {:<32} {}", if c.ok { "ok  " } else { "FAIL" }, c.name, c.detail);
            if let Some(fix) = &c.fix {
                println!("     fix: {fix}");
            }
        }
        println!("{}", if all_ok { "everything is in order" } else { "some checks failed (see fix: lines)" });
    }
    Ok(if all_ok { ExitCode::SUCCESS } else { ExitCode::FAILURE })
}

fn leak(s: String) -> &'static str {
    Box::leak(s.into_boxed_str())
}
