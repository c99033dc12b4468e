//! Every WGSL file parses and validates with naga (no GPU needed).

use wgpu::naga;

#[test]
fn every_shader_parses_and_validates() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shaders");
    let mut on_disk: Vec<String> = std::fs::read_dir(&dir)
        .expect("shaders/ exists")
        .filter_map(|e| e.ok())
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.ends_with(".wgsl"))
        .collect();
    on_disk.sort();
    let mut compiled: Vec<String> = fvr_gpu::shaders::ALL.iter().map(|(n, _)| n.to_string()).collect();
    compiled.sort();
    assert_eq!(
        on_disk, compiled,
        "every shaders/*.wgsl is compiled into fvr_gpu::shaders::ALL"
    );
    for (name, source) in fvr_gpu::shaders::ALL {
        let module =
            naga::front::wgsl::parse_str(source).unwrap_or_else(|e| panic!("{name}: {}", e.emit_to_string(source)));
        let mut validator =
            naga::valid::Validator::new(naga::valid::ValidationFlags::all(), naga::valid::Capabilities::empty());
        validator
            .validate(&module)
            .unwrap_or_else(|e| panic!("{name}: {}", e.emit_to_string(source)));
        println!(
            "{name}: {} functions, {} entry points: valid",
            module.functions.len(),
            module.entry_points.len()
        );
    }
}

/// No shader takes `%` of signed integers. WGSL defines the remainder of a
/// negative `i32` (it truncates), but GLSL leaves it undefined and naga's
/// GLSL writer emits a bare `%` for integers (its writer has a TODO for
/// exactly this), so under wgpu's GL backend such a remainder is whatever
/// the driver makes of it: on Mesa's llvmpipe the finish pass's
/// `(top - r) % mv` read the wrong grid rows for the image's lower half
/// (0.79 relative RMSE). Unsigned remainders are defined everywhere.
#[test]
fn no_shader_takes_the_remainder_of_a_signed_integer() {
    let mut found = Vec::new();
    for (name, source) in fvr_gpu::shaders::ALL {
        let module = naga::front::wgsl::parse_str(source).expect("parses (see the test above)");
        let mut validator =
            naga::valid::Validator::new(naga::valid::ValidationFlags::all(), naga::valid::Capabilities::empty());
        let info = validator.validate(&module).expect("validates (see the test above)");
        let mut functions: Vec<(String, &naga::Function, &naga::valid::FunctionInfo)> = module
            .functions
            .iter()
            .map(|(h, f)| (f.name.clone().unwrap_or_default(), f, &info[h]))
            .collect();
        for (i, ep) in module.entry_points.iter().enumerate() {
            functions.push((ep.name.clone(), &ep.function, info.get_entry_point(i)));
        }
        let (mut remainders, mut signed) = (0, 0);
        for (fname, function, finfo) in functions {
            for (h, expr) in function.expressions.iter() {
                if let naga::Expression::Binary {
                    op: naga::BinaryOperator::Modulo,
                    left,
                    ..
                } = *expr
                {
                    remainders += 1;
                    if finfo[left].ty.inner_with(&module.types).scalar_kind() == Some(naga::ScalarKind::Sint) {
                        signed += 1;
                        let at = function.expressions.get_span(h).location(source);
                        found.push(format!("{name}:{}:{} in {fname}", at.line_number, at.line_position));
                    }
                }
            }
        }
        println!("{name}: {remainders} remainders, {signed} of a signed integer");
    }
    assert!(
        found.is_empty(),
        "`%` of a signed integer (undefined in GLSL): {found:?}"
    );
}
