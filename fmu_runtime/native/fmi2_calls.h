/* The FMI 2.0 calls both FMI 2.0 faces (the Python-backed front fmu_front.c and the standalone
 * models' fmi2_model_face.c) answer alike: what this project's FMUs do not provide
 * (directional and input/output derivatives, fmi2CancelStep), fmi2SetDebugLogging and the
 * fmi2Get*Status calls.
 * Included once by each face, after it has defined its Instance type and the macros
 * ENTER(F) (the instance `w` from `c`, the state machine's check of MASK_fmi2F), NEED and
 * logf_, FACE_TIME(w) (the FMU's time) and FACE_LOG(w) (its LogSink).
 *
 * fmi2Get*Status (FMI 2.0 section 4.2.3): fmi2DoStep is synchronous and never returns
 * fmi2Pending, so fmi2DoStepStatus and fmi2PendingStatus have nothing to report (fmi2Discard);
 * fmi2LastSuccessfulTime is the end of the last completed step (the FMU's time), and
 * fmi2Terminated is false: after a discarded step the FMU does not ask to end the simulation
 * (a master may restore a state and retry). Other kinds do not exist for a type: fmi2Discard. */

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n,
                               const fmi2String categories[]) {
    ENTER(SetDebugLogging);
    if (n > 0 && !categories) {
        logf_(w, fmi2Error, "fmi2SetDebugLogging: categories must not be NULL");
        return fmi2Error;
    }
    if (log_configure(FACE_LOG(w), on, n, (const char *const *)categories) != 0) {
        logf_(w, fmi2Error, "fmi2SetDebugLogging: out of memory; logging is off");
        return fmi2Error;
    }
    return fmi2OK;
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference u[],
                                        size_t nu, const fmi2ValueReference z[], size_t nz,
                                        const fmi2Real dv[], fmi2Real dz[]) {
    (void)u; (void)nu; (void)z; (void)nz; (void)dv; (void)dz;
    ENTER(GetDirectionalDerivative);
    logf_(w, fmi2Error, "fmi2GetDirectionalDerivative is not supported "
          "(providesDirectionalDerivative=false)");
    return fmi2Error;
}

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                       size_t nvr, const fmi2Integer order[],
                                       const fmi2Real value[]) {
    (void)vr; (void)nvr; (void)order; (void)value;
    ENTER(SetRealInputDerivatives);
    logf_(w, fmi2Error, "fmi2SetRealInputDerivatives is not supported (canInterpolateInputs="
          "false): inputs are held constant over a step");
    return fmi2Error;
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                        size_t nvr, const fmi2Integer order[],
                                        fmi2Real value[]) {
    (void)vr; (void)nvr; (void)order; (void)value;
    ENTER(GetRealOutputDerivatives);
    logf_(w, fmi2Error, "fmi2GetRealOutputDerivatives is not supported "
          "(maxOutputDerivativeOrder=0)");
    return fmi2Error;
}

fmi2Status fmi2CancelStep(fmi2Component c) {
    ENTER(CancelStep); /* refused in every state: fmi2DoStep never returns fmi2Pending */
    return fmi2Error;
}

static fmi2Status no_status(Instance *w, const char *function, fmi2StatusKind kind) {
    logf_(w, fmi2Discard, "%s: no status of kind %d (fmi2DoStep is synchronous; available: "
          "fmi2GetRealStatus(fmi2LastSuccessfulTime), fmi2GetBooleanStatus(fmi2Terminated))",
          function, (int)kind);
    return fmi2Discard;
}

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind kind, fmi2Status *value) {
    ENTER(GetStatus);
    NEED(value, "fmi2GetStatus");
    return no_status(w, "fmi2GetStatus", kind);
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind kind, fmi2Real *value) {
    ENTER(GetRealStatus);
    NEED(value, "fmi2GetRealStatus");
    if (kind != fmi2LastSuccessfulTime) return no_status(w, "fmi2GetRealStatus", kind);
    *value = FACE_TIME(w);
    return fmi2OK;
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind kind, fmi2Integer *value) {
    ENTER(GetIntegerStatus);
    NEED(value, "fmi2GetIntegerStatus");
    return no_status(w, "fmi2GetIntegerStatus", kind);
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind kind, fmi2Boolean *value) {
    ENTER(GetBooleanStatus);
    NEED(value, "fmi2GetBooleanStatus");
    if (kind != fmi2Terminated) return no_status(w, "fmi2GetBooleanStatus", kind);
    *value = fmi2False;
    return fmi2OK;
}

fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind kind, fmi2String *value) {
    ENTER(GetStringStatus);
    NEED(value, "fmi2GetStringStatus");
    return no_status(w, "fmi2GetStringStatus", kind);
}
