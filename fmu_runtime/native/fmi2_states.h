/* The FMI 2.0 Co-Simulation state machine every face of this project's FMUs enforces: the
 * states an instance can be in, the calls allowed in each (one mask per function, as in the
 * Modelica Reference FMUs), and their names in messages. Shared by the Python-backed front
 * (fmu_front.c) and the standalone models' face (fmi2_model_face.c). */
#ifndef SMARTPLATE_FMI2_STATES_H
#define SMARTPLATE_FMI2_STATES_H

/* The states of FMI 2.0 Co-Simulation (section 4.2.4) this FMU can be in. fmi2DoStep is
 * synchronous, so stepInProgress and stepCanceled are never entered; start/end and fatal are
 * not instances. */
typedef enum {
    ST_INSTANTIATED = 1 << 0,
    ST_INITIALIZATION = 1 << 1,
    ST_STEP_COMPLETE = 1 << 2,
    ST_STEP_FAILED = 1 << 3,
    ST_TERMINATED = 1 << 4,
    ST_ERROR = 1 << 5,
} Phase;

#define ST_ANY (ST_INSTANTIATED | ST_INITIALIZATION | ST_STEP_COMPLETE | ST_STEP_FAILED | \
                ST_TERMINATED | ST_ERROR)

static inline const char *phase_name(Phase p) {
    switch (p) {
    case ST_INSTANTIATED: return "instantiated";
    case ST_INITIALIZATION: return "initialization mode";
    case ST_STEP_COMPLETE: return "step complete";
    case ST_STEP_FAILED: return "step failed (after fmi2Discard)";
    case ST_TERMINATED: return "terminated";
    case ST_ERROR: return "error";
    }
    return "unknown";
}

/* The states in which each FMI function may be called: the table of section 4.2.4, one mask
 * per function, as in the Modelica Reference FMUs. A call outside its mask returns fmi2Error
 * with a logged message and changes nothing.
 *
 * After fmi2Error. Section 2.1.3: "the simulation cannot be continued with this FMU instance";
 * the host may restore a state saved before (fmi2SetFMUstate) or must call fmi2Reset or
 * fmi2FreeInstance. In state error the table therefore allows exactly: fmi2GetReal/Integer/
 * Boolean/String, fmi2GetDirectionalDerivative and fmi2GetRealOutputDerivatives (to inspect
 * the failure), fmi2GetFMUstate, fmi2SetFMUstate, fmi2FreeFMUstate and the serialization
 * functions (to go back to a saved state), fmi2SetDebugLogging, fmi2Reset and
 * fmi2FreeInstance. Not fmi2Terminate (only from stepComplete or stepFailed), fmi2SetXXX,
 * fmi2DoStep or fmi2GetXXXStatus.
 * This FMU enters state error only when a call failed inside the model (fmi2DoStep), where the
 * model may be left inconsistent. A call it refuses before touching anything (not allowed in
 * the state, a bad argument, a value not applied, a state not restored) returns fmi2Error but
 * leaves the instance exactly as it was, in its state: a host that follows 2.1.3 stops there
 * anyway, and one that corrects the call can go on. A failed fmi2ExitInitializationMode stays
 * in initialization mode, so parameters can be corrected. */
#define MASK_fmi2SetDebugLogging ST_ANY
#define MASK_fmi2SetupExperiment ST_INSTANTIATED
#define MASK_fmi2EnterInitializationMode ST_INSTANTIATED
#define MASK_fmi2ExitInitializationMode ST_INITIALIZATION
#define MASK_fmi2Terminate (ST_STEP_COMPLETE | ST_STEP_FAILED)
#define MASK_fmi2Reset ST_ANY
#define MASK_fmi2GetReal (ST_INITIALIZATION | ST_STEP_COMPLETE | ST_STEP_FAILED | ST_TERMINATED | \
                          ST_ERROR)
#define MASK_fmi2GetInteger MASK_fmi2GetReal
#define MASK_fmi2GetBoolean MASK_fmi2GetReal
#define MASK_fmi2GetString MASK_fmi2GetReal
#define MASK_fmi2SetReal (ST_INSTANTIATED | ST_INITIALIZATION | ST_STEP_COMPLETE)
#define MASK_fmi2SetInteger MASK_fmi2SetReal
#define MASK_fmi2SetBoolean MASK_fmi2SetReal
#define MASK_fmi2SetString MASK_fmi2SetReal
#define MASK_fmi2GetFMUstate ST_ANY
#define MASK_fmi2SetFMUstate ST_ANY
#define MASK_fmi2FreeFMUstate ST_ANY
#define MASK_fmi2SerializedFMUstateSize ST_ANY
#define MASK_fmi2SerializeFMUstate ST_ANY
#define MASK_fmi2DeSerializeFMUstate ST_ANY
#define MASK_fmi2GetDirectionalDerivative MASK_fmi2GetReal
#define MASK_fmi2SetRealInputDerivatives MASK_fmi2SetReal
#define MASK_fmi2GetRealOutputDerivatives (ST_STEP_COMPLETE | ST_STEP_FAILED | ST_TERMINATED | \
                                           ST_ERROR)
#define MASK_fmi2DoStep ST_STEP_COMPLETE
#define MASK_fmi2CancelStep 0 /* stepInProgress only, which a synchronous doStep never enters */
#define MASK_fmi2GetStatus (ST_STEP_COMPLETE | ST_STEP_FAILED | ST_TERMINATED)
#define MASK_fmi2GetRealStatus MASK_fmi2GetStatus
#define MASK_fmi2GetIntegerStatus MASK_fmi2GetStatus
#define MASK_fmi2GetBooleanStatus MASK_fmi2GetStatus
#define MASK_fmi2GetStringStatus MASK_fmi2GetStatus

#endif
