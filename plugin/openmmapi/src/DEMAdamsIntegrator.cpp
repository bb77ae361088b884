#include "DEMAdamsIntegrator.h"
#include "VibroOpenMMKernels.h"
#include "openmm/Context.h"
#include "openmm/OpenMMException.h"
#include "openmm/internal/ContextImpl.h"
#include <cmath>
#include <sstream>

using namespace VibroOpenMM;
using namespace OpenMM;
using namespace std;

DEMAdamsIntegrator::DEMAdamsIntegrator(double stepSize, Scheme scheme, double startTime)
    : scheme(scheme), startTime(startTime), gravityX(0.0), gravityY(0.0), rotation(true) {
    if (!(stepSize > 0))
        throw OpenMMException("DEMAdamsIntegrator: the step size must be positive (ms)");
    if (scheme != PECE && scheme != PEC)
        throw OpenMMException("DEMAdamsIntegrator: scheme must be PECE or PEC");
    setStepSize(stepSize);
    setConstraintTolerance(1e-5);
}

void DEMAdamsIntegrator::setGravity(double gx, double gy) {
    gravityX = gx;
    gravityY = gy;
}

void DEMAdamsIntegrator::getGravity(double& gx, double& gy) const {
    gx = gravityX;
    gy = gravityY;
}

void DEMAdamsIntegrator::setRotation(bool rotation) {
    this->rotation = rotation;
}

int DEMAdamsIntegrator::addBody(double cx, double cy) {
    Body body;
    body.cx = cx;
    body.cy = cy;
    body.ramp = 0.0;
    bodies.push_back(body);
    return (int) bodies.size() - 1;
}

static void checkBody(int body, int numBodies) {
    if (body < 0 || body >= numBodies) {
        stringstream message;
        message << "DEMAdamsIntegrator: body " << body << " out of range (" << numBodies << " bodies); add it with addBody";
        throw OpenMMException(message.str());
    }
}

const DEMAdamsIntegrator::Body& DEMAdamsIntegrator::getBody(int body) const {
    checkBody(body, bodies.size());
    return bodies[body];
}

void DEMAdamsIntegrator::addTranslationHarmonic(int body, double ax, double ay, double omega, double px, double py,
                                                double dx0, double dy0) {
    checkBody(body, bodies.size());
    bodies[body].translation.push_back({ax, ay, omega, px, py, dx0, dy0});
}

void DEMAdamsIntegrator::addRotationHarmonic(int body, double amplitude, double omega, double phase, double theta0) {
    checkBody(body, bodies.size());
    bodies[body].rotation.push_back({amplitude, omega, phase, theta0});
}

void DEMAdamsIntegrator::setBodyRamp(int body, double ramp) {
    checkBody(body, bodies.size());
    if (!(ramp >= 0) || !std::isfinite(ramp))
        throw OpenMMException("DEMAdamsIntegrator: the ramp of a body must be finite and >= 0 (ms)");
    bodies[body].ramp = ramp;
}

double DEMAdamsIntegrator::getBodyRamp(int body) const {
    checkBody(body, bodies.size());
    return bodies[body].ramp;
}

void DEMAdamsIntegrator::setBodyAngleParameter(int body, const string& name) {
    checkBody(body, bodies.size());
    bodies[body].angleParameter = name;
}

string DEMAdamsIntegrator::getBodyAngleParameter(int body) const {
    checkBody(body, bodies.size());
    return bodies[body].angleParameter;
}

void DEMAdamsIntegrator::setSampleTimeParameter(const string& name) {
    sampleParameter = name;
}

int DEMAdamsIntegrator::addParticle(bool boundary, int body, double rx, double ry, double mass, double inertia,
                                    double dragLinear, double dragAngular) {
    if (boundary)
        checkBody(body, bodies.size());
    if (!(mass > 0) || (!boundary && !(inertia > 0)))
        throw OpenMMException("DEMAdamsIntegrator: a particle needs a positive mass (g) and, for media, inertia (g mm^2)");
    particles.push_back({boundary, boundary ? body : -1, rx, ry, mass, inertia, dragLinear, dragAngular});
    return (int) particles.size() - 1;
}

void DEMAdamsIntegrator::getParticleParameters(int index, bool& boundary, int& body, double& rx, double& ry,
                                               double& mass, double& inertia, double& dragLinear, double& dragAngular) const {
    if (index < 0 || index >= (int) particles.size())
        throw OpenMMException("DEMAdamsIntegrator: particle index out of range");
    const Particle& p = particles[index];
    boundary = p.boundary;
    body = p.body;
    rx = p.rx;
    ry = p.ry;
    mass = p.mass;
    inertia = p.inertia;
    dragLinear = p.dragLinear;
    dragAngular = p.dragAngular;
}

void DEMAdamsIntegrator::initialize(ContextImpl& contextRef) {
    if (owner != NULL && &contextRef.getOwner() != owner)
        throw OpenMMException("This Integrator is already bound to a context");
    if (contextRef.getSystem().getNumParticles() != (int) particles.size()) {
        stringstream message;
        message << "DEMAdamsIntegrator: " << particles.size() << " particles added, the System has "
                << contextRef.getSystem().getNumParticles() << "; add one per System particle";
        throw OpenMMException(message.str());
    }
    context = &contextRef;
    owner = &contextRef.getOwner();
    kernel = context->getPlatform().createKernel(IntegrateDEMAdamsStepKernel::Name(), contextRef);
    kernel.getAs<IntegrateDEMAdamsStepKernel>().initialize(contextRef.getSystem(), *this);
}

void DEMAdamsIntegrator::cleanup() {
    kernel = Kernel();
}

vector<string> DEMAdamsIntegrator::getKernelNames() {
    vector<string> names;
    names.push_back(IntegrateDEMAdamsStepKernel::Name());
    return names;
}

static void checkContext(const ContextImpl* context) {
    if (context == NULL)
        throw OpenMMException("DEMAdamsIntegrator: not bound to a Context; create a Context with it first");
}

double DEMAdamsIntegrator::computeKineticEnergy() {
    checkContext(context);
    return kernel.getAs<IntegrateDEMAdamsStepKernel>().computeKineticEnergy(*context, *this);
}

long long DEMAdamsIntegrator::getStepCount() const {
    checkContext(context);
    return kernel.getAs<IntegrateDEMAdamsStepKernel>().getStepCount();
}

double DEMAdamsIntegrator::getTime() const {
    checkContext(context);
    return kernel.getAs<IntegrateDEMAdamsStepKernel>().getTime();
}

double DEMAdamsIntegrator::getGlobalVariableByName(const string& name) const {
    if (name == "t")
        return getTime();
    if (name == "nstep")
        return (double) getStepCount();
    throw OpenMMException("DEMAdamsIntegrator: no global variable '" + name + "' (use t or nstep)");
}

void DEMAdamsIntegrator::setGlobalVariableByName(const string& name, double value) {
    checkContext(context);
    IntegrateDEMAdamsStepKernel& k = kernel.getAs<IntegrateDEMAdamsStepKernel>();
    if (name == "t")
        k.setTime(value);
    else if (name == "nstep") {
        if (!(value >= 0) || value != floor(value))
            throw OpenMMException("DEMAdamsIntegrator: nstep must be a non-negative whole number");
        k.setStepCount((long long) value);
    }
    else
        throw OpenMMException("DEMAdamsIntegrator: no global variable '" + name + "' (use t or nstep)");
}

vector<double> DEMAdamsIntegrator::getPerDofValues(const string& name) const {
    checkContext(context);
    vector<double> values;
    kernel.getAs<IntegrateDEMAdamsStepKernel>().getPerDofValues(*context, name, values);
    return values;
}

void DEMAdamsIntegrator::setPerDofValues(const string& name, const vector<double>& values) {
    checkContext(context);
    if (values.size() != 3 * particles.size())
        throw OpenMMException("DEMAdamsIntegrator: setPerDofValues needs 3 values per particle");
    kernel.getAs<IntegrateDEMAdamsStepKernel>().setPerDofValues(*context, name, values);
}

void DEMAdamsIntegrator::step(int steps) {
    checkContext(context);
    IntegrateDEMAdamsStepKernel& k = kernel.getAs<IntegrateDEMAdamsStepKernel>();
    for (int i = 0; i < steps; i++) {
        context->updateContextState();
        k.execute(*context, *this);
    }
    k.finishSteps(*context);
    context->setTime(k.getTime());
}

void DEMAdamsIntegrator::createCheckpoint(ostream& stream) const {
    kernel.getAs<IntegrateDEMAdamsStepKernel>().createCheckpoint(*context, stream);
}

void DEMAdamsIntegrator::loadCheckpoint(istream& stream) {
    kernel.getAs<IntegrateDEMAdamsStepKernel>().loadCheckpoint(*context, stream);
}
