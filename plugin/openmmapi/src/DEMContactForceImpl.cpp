#include "internal/DEMContactForceImpl.h"
#include "VibroOpenMMKernels.h"
#include "openmm/OpenMMException.h"
#include "openmm/internal/ContextImpl.h"
#include <algorithm>
#include <cmath>

using namespace VibroOpenMM;
using namespace OpenMM;
using namespace std;

DEMContactForceImpl::DEMContactForceImpl(const DEMContactForce& owner) : owner(owner) {
}

void DEMContactForceImpl::initialize(ContextImpl& context) {
    const System& system = context.getSystem();
    if (owner.getNumParticles() != system.getNumParticles())
        throw OpenMMException("DEMContactForce: the force has " + to_string(owner.getNumParticles()) +
                              " particles but the System has " + to_string(system.getNumParticles()) +
                              "; call addParticle once for every particle of the System");
    numParticles = owner.getNumParticles();
    includeElastic = owner.getIncludeElastic();
    rotatingBodies = owner.getRotatingBodies();
    kernel = context.getPlatform().createKernel(CalcDEMContactForceKernel::Name(), context);
    kernel.getAs<CalcDEMContactForceKernel>().initialize(system, owner);
}

double DEMContactForceImpl::calcForcesAndEnergy(ContextImpl& context, bool includeForces, bool includeEnergy, int groups) {
    if ((groups & (1 << owner.getForceGroup())) != 0)
        return kernel.getAs<CalcDEMContactForceKernel>().execute(context, includeForces, includeEnergy);
    return 0.0;
}

map<string, double> DEMContactForceImpl::getDefaultParameters() {
    map<string, double> parameters;
    parameters[DEMContactForce::sampleTimeParameter()] = -1.0;
    for (int body : owner.getRotatingBodies())
        parameters[DEMContactForce::bodyAngleParameter(body)] = 0.0;
    return parameters;
}

vector<string> DEMContactForceImpl::getKernelNames() {
    return {CalcDEMContactForceKernel::Name()};
}

void DEMContactForceImpl::updateParametersInContext(ContextImpl& context) {
    if (owner.getNumParticles() != numParticles)
        throw OpenMMException("DEMContactForce.updateParametersInContext: the number of particles changed (" +
                              to_string(numParticles) + " -> " + to_string(owner.getNumParticles()) +
                              "); build a new Context instead");
    if (owner.getIncludeElastic() != includeElastic)
        throw OpenMMException("DEMContactForce.updateParametersInContext: includeElastic cannot change in a "
                              "Context; build a new Context instead");
    if (owner.getRotatingBodies() != rotatingBodies)
        throw OpenMMException("DEMContactForce.updateParametersInContext: the set of rotating bodies cannot "
                              "change in a Context; build a new Context instead");
    kernel.getAs<CalcDEMContactForceKernel>().copyParametersToContext(context, owner);
    context.systemChanged();
}

void DEMContactForceImpl::drainEvents(ContextImpl& context, vector<double>& events) {
    kernel.getAs<CalcDEMContactForceKernel>().drainEvents(context, events);
}

void DEMContactForceImpl::getContactState(ContextImpl& context, vector<double>& state) {
    kernel.getAs<CalcDEMContactForceKernel>().getContactState(context, state);
}

void DEMContactForceImpl::setContactState(ContextImpl& context, const vector<double>& state) {
    kernel.getAs<CalcDEMContactForceKernel>().setContactState(context, state);
}

void DEMContactForceImpl::getStepMaxOverlapFractions(ContextImpl& context, vector<double>& fractions) {
    kernel.getAs<CalcDEMContactForceKernel>().getStepMaxOverlapFractions(context, fractions);
}

void DEMContactForceImpl::getParticleArrays(const DEMContactForce& force, vector<double>& radius, vector<int>& type,
                                            vector<int>& role, vector<int>& body, vector<int>& segment,
                                            vector<double>& normalX, vector<double>& normalY, vector<double>& arcs,
                                            vector<int>& rotationSlot) {
    const int n = force.getNumParticles();
    const vector<int> rotatingBodies = force.getRotatingBodies();
    for (vector<double>* v : {&radius, &normalX, &normalY})
        v->resize(n);
    arcs.assign(9 * (size_t) n, 0.0);
    for (vector<int>* v : {&type, &role, &body, &segment, &rotationSlot})
        v->resize(n);
    for (int i = 0; i < n; i++) {
        force.getParticleParameters(i, radius[i], type[i], role[i], body[i], segment[i], normalX[i], normalY[i]);
        rotationSlot[i] = -1;
        if (role[i] == DEMContactForce::Boundary) {
            double* a = &arcs[9 * (size_t) i];
            force.getBoundaryArc(i, a[0], a[1], a[2], a[3], a[4], a[5], a[6], a[7], a[8]);
            if (!isfinite(a[0]))
                throw OpenMMException("DEMContactForce: boundary particle " + to_string(i) +
                                      " has no arc; call setBoundaryArc for every boundary particle");
            auto it = lower_bound(rotatingBodies.begin(), rotatingBodies.end(), body[i]);
            if (it != rotatingBodies.end() && *it == body[i])
                rotationSlot[i] = (int) (it - rotatingBodies.begin());
        }
    }
}
