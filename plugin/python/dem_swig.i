/*
 * SWIG interface of the vibro-openmm plugin: vibro_openmm._lib.dem_swig.
 *
 * OpenMM's own interface (OpenMMSwigHeaders.i, shipped in the openmm wheel under
 * OpenMM.libs/include/swig) is %import-ed, so DEMContactForce derives from openmm.Force in Python and
 * System.addForce accepts it. The wheel's typemaps.i converts Python sequences to
 * const std::vector<double>& and strips OpenMM units from doubles.
 */
%module(package="vibro_openmm._lib") dem_swig

%import(module="openmm") "OpenMMSwigHeaders.i"

%{
#define NPY_NO_DEPRECATED_API NPY_1_7_API_VERSION
#include <numpy/arrayobject.h>
#include "OpenMM.h"
#include "OpenMMAmoeba.h"
#include "OpenMMDrude.h"
#include "openmm/RPMDIntegrator.h"
#include "openmm/RPMDMonteCarloBarostat.h"
#include "DEMContactForce.h"
#include "DEMAdamsIntegrator.h"

/* typemaps.i reads NumPy arrays directly where NumPy can be imported. */
static bool isNumpyAvailable() {
    static bool checked = false, available = false;
    if (!checked) {
        checked = true;
        available = (_import_array() >= 0);
        if (!available)
            PyErr_Clear();
    }
    return available;
}
%}

%include "std_string.i"
%include "typemaps.i"

/* std::vector<double> results become Python lists of floats. */
%typemap(out) std::vector<double> {
    $result = PyList_New($1.size());
    for (size_t k = 0; k < $1.size(); k++)
        PyList_SET_ITEM($result, k, PyFloat_FromDouble($1[k]));
}
%typemap(out) std::vector<int> {
    $result = PyList_New($1.size());
    for (size_t k = 0; k < $1.size(); k++)
        PyList_SET_ITEM($result, k, PyLong_FromLong($1[k]));
}

/* OpenMM exceptions become Python OpenMMException (as in openmm), other C++ exceptions Exception. */
%exception {
    try {
        $action
    } catch (std::exception& e) {
        PyObject* mm = PyImport_AddModule("openmm");
        PyObject* openmm_exception = mm ? PyObject_GetAttrString(mm, "OpenMMException") : NULL;
        PyErr_SetString(openmm_exception ? openmm_exception : PyExc_Exception, const_cast<char*>(e.what()));
        Py_XDECREF(openmm_exception);
        SWIG_fail;
    }
}

%apply double& OUTPUT {double& radius, double& nx, double& ny, double& curvature, double& startT, double& startH, double& startC, double& startS, double& endT, double& endH, double& endC, double& endS};
%apply int& OUTPUT {int& type, int& role, int& body, int& segment};
%apply double& OUTPUT {double& eStar, double& damping, double& kn, double& mu, double& gammaT, double& muR};

%feature("notabstract") VibroOpenMM::DEMContactForce;
%ignore VibroOpenMM::DEMContactForce::createImpl;

#define OPENMM_EXPORT_VIBRO
%include "DEMContactForce.h"

/* The native ABM4 integrator (docs/native.md); its nested structs are C++-side data. */
%ignore VibroOpenMM::DEMAdamsIntegrator::getBody;
%ignore VibroOpenMM::DEMAdamsIntegrator::getParticleParameters;
%ignore VibroOpenMM::DEMAdamsIntegrator::Body;
%ignore VibroOpenMM::DEMAdamsIntegrator::Particle;
%ignore VibroOpenMM::DEMAdamsIntegrator::TranslationHarmonic;
%ignore VibroOpenMM::DEMAdamsIntegrator::RotationHarmonic;
%feature("notabstract") VibroOpenMM::DEMAdamsIntegrator;
%apply double& OUTPUT {double& gx, double& gy};
%include "DEMAdamsIntegrator.h"
%clear double& gx, double& gy;

%extend VibroOpenMM::DEMAdamsIntegrator {
%pythoncode %{
    def getPerDofVariableByName(self, name):
        """Per-DOF state (phi, a0..a3, u0..u3) as a list of Vec3, one per particle."""
        import openmm
        v = self.getPerDofValues(name)
        return [openmm.Vec3(v[3 * i], v[3 * i + 1], v[3 * i + 2]) for i in range(len(v) // 3)]

    def setPerDofVariableByName(self, name, values):
        """Set per-DOF state (phi, a0..a3, u0..u3) from one (x, y, z) per particle."""
        self.setPerDofValues(name, [float(c) for row in values for c in row])
%}
}

%clear double& radius, double& nx, double& ny, double& curvature, double& startT, double& startH, double& startC, double& startS, double& endT, double& endH, double& endC, double& endS;
%clear int& type, int& role, int& body, int& segment;
%clear double& eStar, double& damping, double& kn, double& mu, double& gammaT, double& muR;

%extend VibroOpenMM::DEMContactForce {
    /* The per-call cast OpenMM's factory gives its own forces, for forces read back from a System. */
    static VibroOpenMM::DEMContactForce& cast(OpenMM::Force& force) {
        return dynamic_cast<VibroOpenMM::DEMContactForce&>(force);
    }
    static bool isinstance(OpenMM::Force& force) {
        return (dynamic_cast<VibroOpenMM::DEMContactForce*>(&force) != NULL);
    }
}
