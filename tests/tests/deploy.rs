//! The deployment script: `deploy/install.sh --root DIR` stages everything the robot's control PC
//! gets, and the staged scenario, model and (here, mock) iob library pass `stack validate`.

use std::process::Command;

use stack_tests::*;

#[test]
fn the_install_script_stages_a_valid_robot_set_up() {
    bin_dir(); // the binaries it installs exist
    let root = temp_dir("deploy");
    let mock = bin_dir().join("libiob_mock.so");
    let output = Command::new("bash")
        .arg(repo_root().join("deploy/install.sh"))
        .args(["--root", root.to_str().unwrap(), "--iob-library", mock.to_str().unwrap()])
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&output.stdout);
    assert!(output.status.success(), "{stdout}{}", String::from_utf8_lossy(&output.stderr));
    assert!(stdout.contains(&format!("staged under {}", root.display())), "{stdout}");
    assert!(stdout.contains("ok:   iob library"), "the check found the library: {stdout}");
    for file in [
        "opt/hrp4/bin/stack",
        "opt/hrp4/bin/hal-hrp4",
        "opt/hrp4/bin/rt-loop",
        "opt/hrp4/bin/pattern-worker",
        "opt/hrp4/bin/hrp4-irq-affinity",
        "opt/hrp4/share/hrp4/models/hrp4c/robot.toml",
        "opt/hrp4/share/hrp4/models/hrp4c/hrp4c.urdf",
        "etc/security/limits.d/99-hrp4.conf",
        "etc/systemd/logind.conf.d/hrp4.conf",
    ] {
        assert!(root.join(file).is_file(), "{file} not installed");
    }
    let unit = std::fs::read_to_string(root.join("etc/systemd/system/hrp4-stack.service")).unwrap();
    for line in ["User=hrp4", "LimitRTPRIO=95", "LimitMEMLOCK=infinity", "RemoveIPC=no", "Restart=no", "KillMode=mixed"]
    {
        assert!(unit.lines().any(|l| l == line), "{line} missing from the unit:\n{unit}");
    }
    assert!(
        unit.contains("ExecStart=/bin/sh -c 'exec /opt/hrp4/bin/stack run /etc/hrp4/scenario.toml --log"),
        "{unit}"
    );
    assert!(!unit.contains('@'), "a placeholder left: {unit}");
    let irq = std::fs::read_to_string(root.join("etc/systemd/system/hrp4-irq-affinity.service")).unwrap();
    assert!(irq.contains("ExecStart=/opt/hrp4/bin/hrp4-irq-affinity 1"), "the rt-loop's core: {irq}");
    let logind = std::fs::read_to_string(root.join("etc/systemd/logind.conf.d/hrp4.conf")).unwrap();
    assert!(logind.contains("[Login]\nRemoveIPC=no"), "{logind}");

    // The staged scenario, pointed at the staged tree, is valid for the staged stack.
    let scenario = std::fs::read_to_string(root.join("etc/hrp4/scenario.toml")).unwrap();
    assert!(scenario.contains("hal = \"iob\"") && !scenario.contains('@'), "{scenario}");
    let relocated = root.join("scenario_in_root.toml");
    std::fs::write(&relocated, scenario.replace("\"/opt/hrp4/", &format!("\"{}/opt/hrp4/", root.display()))).unwrap();
    let validate = Command::new(root.join("opt/hrp4/bin/stack")).arg("validate").arg(&relocated).output().unwrap();
    assert!(
        validate.status.success(),
        "stack validate: {}{}",
        String::from_utf8_lossy(&validate.stdout),
        String::from_utf8_lossy(&validate.stderr)
    );
}
