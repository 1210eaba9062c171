//! JSON schemas of the log channels (`jsonschema` encoding, so Foxglove plots them by
//! field path).

/// A 2-vector in SI units.
const VEC2: &str = r#"{"type":"array","items":{"type":"number"},"minItems":2,"maxItems":2}"#;

/// Schema of `/control`.
pub fn control() -> String {
    let fields = ["q", "qd", "y", "v", "omega_d", "tau", "rho", "xi", "z_hat"];
    let mut props = String::from(r#""cycle":{"type":"integer"},"t":{"type":"number","description":"s"},"#);
    for f in fields {
        props.push_str(&format!(r#""{f}":{VEC2},"#));
    }
    props.push_str(r#""e_c":{"type":"number","description":"contouring error, m"},"saturated":{"type":"integer"}"#);
    format!(r#"{{"title":"ControlRecord","type":"object","properties":{{{props}}}}}"#)
}

/// Schema of `/timing`.
pub fn timing() -> String {
    r#"{"title":"TimingRecord","type":"object","properties":{"cycle":{"type":"integer"},"t":{"type":"number"},"wake_latency_us":{"type":"number"},"work_us":{"type":"number","description":"wall time from waking to the RPDOs sent, µs"},"work_cpu_us":{"type":"number","description":"CPU time of the control thread in the cycle, µs"},"reply_wait_us":{"type":"number"},"missing":{"type":"integer","description":"drives without a TPDO this cycle, bit i = drive i"},"overruns":{"type":"integer"},"ring_drops":{"type":"integer"}}}"#.to_string()
}

/// Schema of `/can`.
pub fn can() -> String {
    r#"{"title":"CanRecord","type":"object","properties":{"t":{"type":"number"},"tx":{"type":"boolean"},"id":{"type":"integer"},"len":{"type":"integer"},"data":{"type":"array","items":{"type":"integer"}}}}"#.to_string()
}

/// Schema of `/events`.
pub fn events() -> String {
    r#"{"title":"Event","type":"object","properties":{"t":{"type":"number"},"event":{"type":"string"}},"additionalProperties":true}"#
        .to_string()
}
