//! One generic request-response service, as [`crate::Topic`] is for publish-subscribe.
//!
//! A [`ControlService`] names a service and its message types. [`ControlServer`] and
//! [`ControlClient`] are written once over it: the open (with the shared QoS and the schema
//! attribute, [`crate::Ipc::server`] / [`crate::Ipc::client`]), the schema check of each request,
//! the poll loop that answers every pending request, the request ids and the bounded wait for an
//! answer. The trait's few methods are the calls whose iceoryx2 signature depends on whether the
//! request payload is a slice; each is one line in its impl.
//!
//! The two services:
//! - [`DaemonControl`]: `<prefix>/daemon/control`, payload `[ReferenceSegment]` (empty unless
//!   [`ControlKind::LoadReference`]) with user header [`ControlRequest`], answer
//!   [`ControlResponse`];
//! - [`PlantControl`]: `<prefix>/plant/control`, payload [`PlantControlRequest`], answer
//!   [`PlantControlResponse`].
//!
//! Neither side ever blocks without a bound: the server only polls, and the client waits at most
//! its `timeout`.

use crate::conn::{ice, Svc};
use crate::control::{
    ControlError, ControlKind, ControlRequest, ControlResponse, FaultInjection, PlantControlKind,
    PlantControlRequest, PlantControlResponse, Response,
};
use crate::msg::{ControllerStatus, PlantStatus};
use crate::reference::{OwnedReference, ReferenceSegment};
use crate::{service, Ipc, IpcError, SCHEMA_VERSION};
use iceoryx2::active_request::ActiveRequest;
use iceoryx2::pending_response::PendingResponse;
use iceoryx2::port::client::Client;
use iceoryx2::port::server::Server;
use iceoryx2::port::ReceiveError;
use iceoryx2::prelude::*;
use iceoryx2::service::attribute::AttributeVerifier;
use iceoryx2::service::builder::request_response::{Builder, RequestResponseOpenOrCreateError};
use iceoryx2::service::port_factory::client::ClientCreateError;
use iceoryx2::service::port_factory::request_response::PortFactory;
use std::fmt::Debug;
use std::time::{Duration, Instant};

/// The service's port factory.
pub type Factory<S> = PortFactory<
    Svc,
    <S as ControlService>::Request,
    <S as ControlService>::Header,
    <S as ControlService>::Response,
    (),
>;
/// The service's server port.
pub type ServerPort<S> = Server<
    Svc,
    <S as ControlService>::Request,
    <S as ControlService>::Header,
    <S as ControlService>::Response,
    (),
>;
/// The service's client port.
pub type ClientPort<S> = Client<
    Svc,
    <S as ControlService>::Request,
    <S as ControlService>::Header,
    <S as ControlService>::Response,
    (),
>;
/// A request the server holds until it answers.
pub type Active<S> = ActiveRequest<
    Svc,
    <S as ControlService>::Request,
    <S as ControlService>::Header,
    <S as ControlService>::Response,
    (),
>;
/// A sent request whose answer is awaited.
pub type Pending<S> = PendingResponse<
    Svc,
    <S as ControlService>::Request,
    <S as ControlService>::Header,
    <S as ControlService>::Response,
    (),
>;
/// The service builder before its final open.
pub type ServiceBuilder<S> = Builder<
    <S as ControlService>::Request,
    <S as ControlService>::Header,
    <S as ControlService>::Response,
    (),
    Svc,
>;

/// What the generic server needs of an answer ([`Response`] of the server's status `S`).
pub trait ResponseOf<S> {
    /// A refusal.
    fn refusal(id: u64, e: ControlError, status: S, msg: &str) -> Self;
    /// Sets the id the answer echoes.
    fn set_request_id(&mut self, id: u64);
}

impl<S: Default> ResponseOf<S> for Response<S> {
    fn refusal(id: u64, e: ControlError, status: S, msg: &str) -> Self {
        Response::error(id, e, status, msg)
    }
    fn set_request_id(&mut self, id: u64) {
        self.request_id = id;
    }
}

/// A vservo request-response service: its name and its message types.
pub trait ControlService: Sized + 'static {
    /// Service name suffix (see [`crate::service`]).
    const SERVICE: &'static str;
    /// Who serves it, for messages ("daemon", "plant").
    const SERVER: &'static str;
    /// The request payload (a slice or one message).
    type Request: Debug + IceoryxSend + ?Sized;
    /// The request's user header (`()` when the payload carries everything).
    type Header: Debug + Copy + Default + ZeroCopySend;
    /// The server's status, which every answer carries.
    type Status: Debug + Copy + Default + 'static;
    /// The answer: always [`Response`] of the status.
    type Response: Debug + Copy + ZeroCopySend + ResponseOf<Self::Status>;

    /// Opens or creates the service (the QoS is already set on `b`).
    fn open(
        b: ServiceBuilder<Self>,
        v: &AttributeVerifier,
    ) -> Result<Factory<Self>, RequestResponseOpenOrCreateError>;
    /// Creates a client port.
    fn client_port(f: &Factory<Self>) -> Result<ClientPort<Self>, ClientCreateError>;
    /// Takes the next pending request.
    fn receive(p: &ServerPort<Self>) -> Result<Option<Active<Self>>, ReceiveError>;
    /// The parts of a request the handler sees (a slice is cut to its declared length).
    fn parts(a: &Active<Self>) -> (&Self::Header, &Self::Request);
    /// The request's schema version and id.
    fn identify(h: &Self::Header, r: &Self::Request) -> (u32, u64);
}

/// The daemon's control service (tools -> daemon).
#[derive(Debug, Clone, Copy)]
pub enum DaemonControl {}

impl ControlService for DaemonControl {
    const SERVICE: &'static str = service::DAEMON_CONTROL;
    const SERVER: &'static str = "daemon";
    type Request = [ReferenceSegment];
    type Header = ControlRequest;
    type Response = ControlResponse;
    type Status = ControllerStatus;

    fn open(
        b: ServiceBuilder<Self>,
        v: &AttributeVerifier,
    ) -> Result<Factory<Self>, RequestResponseOpenOrCreateError> {
        b.open_or_create_with_attributes(v)
    }
    fn client_port(f: &Factory<Self>) -> Result<ClientPort<Self>, ClientCreateError> {
        f.client_builder()
            .initial_max_slice_len(crate::conn::qos::INITIAL_SEGMENTS)
            .allocation_strategy(AllocationStrategy::PowerOfTwo)
            .create()
    }
    fn receive(p: &ServerPort<Self>) -> Result<Option<Active<Self>>, ReceiveError> {
        p.receive()
    }
    fn parts(a: &Active<Self>) -> (&ControlRequest, &[ReferenceSegment]) {
        let h = a.user_header();
        let segs: &[ReferenceSegment] = if h.kind() == ControlKind::LoadReference {
            let p = a.payload();
            &p[..(h.reference.n_segments as usize).min(p.len())]
        } else {
            &[]
        };
        (h, segs)
    }
    fn identify(h: &ControlRequest, _: &[ReferenceSegment]) -> (u32, u64) {
        (h.schema_version, h.request_id)
    }
}

/// The plant's control service (fault injection; tools and tests -> plant).
#[derive(Debug, Clone, Copy)]
pub enum PlantControl {}

impl ControlService for PlantControl {
    const SERVICE: &'static str = service::PLANT_CONTROL;
    const SERVER: &'static str = "plant";
    type Request = PlantControlRequest;
    type Header = ();
    type Response = PlantControlResponse;
    type Status = PlantStatus;

    fn open(
        b: ServiceBuilder<Self>,
        v: &AttributeVerifier,
    ) -> Result<Factory<Self>, RequestResponseOpenOrCreateError> {
        b.open_or_create_with_attributes(v)
    }
    fn client_port(f: &Factory<Self>) -> Result<ClientPort<Self>, ClientCreateError> {
        f.client_builder().create()
    }
    fn receive(p: &ServerPort<Self>) -> Result<Option<Active<Self>>, ReceiveError> {
        p.receive()
    }
    fn parts(a: &Active<Self>) -> (&(), &PlantControlRequest) {
        (a.user_header(), a.payload())
    }
    fn identify(_: &(), r: &PlantControlRequest) -> (u32, u64) {
        (r.schema_version, r.request_id)
    }
}

/// Opening request-response services: one builder with the shared QoS and the schema attribute
/// for every [`ControlService`].
impl Ipc {
    /// The server of a request-response service, e.g. `ipc.server::<DaemonControl>()`.
    pub fn server<S: ControlService>(&self) -> Result<ControlServer<S>, IpcError> {
        let (service, f) = self.request_response::<S>()?;
        let port = f
            .server_builder()
            .create()
            .map_err(|e| ice("create a server on", &service, e))?;
        Ok(ControlServer { port, service })
    }

    /// A client of a request-response service, e.g. `ipc.client::<PlantControl>()`.
    pub fn client<S: ControlService>(&self) -> Result<ControlClient<S>, IpcError> {
        let (service, f) = self.request_response::<S>()?;
        let port = S::client_port(&f).map_err(|e| ice("create a client on", &service, e))?;
        Ok(ControlClient {
            port,
            service,
            next_id: 1,
        })
    }

    fn request_response<S: ControlService>(&self) -> Result<(String, Factory<S>), IpcError> {
        let (s, name) = self.service_name(S::SERVICE)?;
        let b = self
            .node
            .service_builder(&name)
            .request_response::<S::Request, S::Response>()
            .request_user_header::<S::Header>()
            .max_clients(crate::conn::qos::MAX_CLIENTS)
            .max_servers(crate::conn::qos::MAX_SERVERS)
            .max_nodes(crate::conn::qos::MAX_NODES);
        let f = S::open(b, &self.verifier(&s)?)
            .map_err(|e| self.open_failure(&s, &name, MessagingPattern::RequestResponse, e))?;
        Ok((s, f))
    }
}

/// The server side of a [`ControlService`].
#[derive(Debug)]
pub struct ControlServer<S: ControlService> {
    pub(crate) port: ServerPort<S>,
    pub(crate) service: String,
}

impl<S: ControlService> ControlServer<S> {
    /// Answers every pending request with `handler` (never blocks). A request of another
    /// schema version is refused with [`ControlError::SchemaMismatch`] without calling the
    /// handler. The handler sees the request in shared memory: copy what it keeps (e.g.
    /// [`OwnedReference::from_wire`]). Answers echo the request's id. Returns the number
    /// answered.
    pub fn poll<F>(&self, status: S::Status, mut handler: F) -> Result<usize, IpcError>
    where
        F: FnMut(&S::Header, &S::Request) -> S::Response,
    {
        let mut n = 0;
        while let Some(active) =
            S::receive(&self.port).map_err(|e| ice("receive a request on", &self.service, e))?
        {
            let (header, request) = S::parts(&active);
            let (version, id) = S::identify(header, request);
            let resp = if version != SCHEMA_VERSION {
                S::Response::refusal(
                    id,
                    ControlError::SchemaMismatch,
                    status,
                    &format!(
                        "client speaks schema v{version}, {} v{SCHEMA_VERSION}",
                        S::SERVER
                    ),
                )
            } else {
                let mut r = handler(header, request);
                r.set_request_id(id);
                r
            };
            active
                .send_copy(resp)
                .map_err(|e| ice("send a response on", &self.service, e))?;
            n += 1;
        }
        Ok(n)
    }
}

/// The client side of a [`ControlService`].
#[derive(Debug)]
pub struct ControlClient<S: ControlService> {
    pub(crate) port: ClientPort<S>,
    pub(crate) service: String,
    pub(crate) next_id: u64,
}

impl<S: ControlService> ControlClient<S> {
    /// The id of the next request.
    fn take_id(&mut self) -> u64 {
        let id = self.next_id;
        self.next_id += 1;
        id
    }

    /// Waits for the answer to `pending`: [`IpcError::NoServer`] when nobody received it,
    /// [`IpcError::Timeout`] after `timeout`.
    fn wait(&self, pending: Pending<S>, timeout: Duration) -> Result<S::Response, IpcError> {
        if pending.number_of_server_connections() == 0 {
            return Err(IpcError::NoServer(self.service.clone()));
        }
        let start = Instant::now();
        loop {
            match pending.receive() {
                Ok(Some(r)) => return Ok(*r.payload()),
                Ok(None) => {}
                Err(e) => return Err(ice("receive a response on", &self.service, e)),
            }
            if start.elapsed() > timeout {
                return Err(IpcError::Timeout(self.service.clone(), timeout));
            }
            std::thread::sleep(Duration::from_micros(200));
        }
    }
}

impl ControlClient<DaemonControl> {
    /// Sends a request (with the reference for LoadReference) and waits for its answer.
    pub fn request(
        &mut self,
        kind: ControlKind,
        reference: Option<&OwnedReference>,
        timeout: Duration,
    ) -> Result<ControlResponse, IpcError> {
        let mut header = ControlRequest::new(kind, self.take_id());
        if let Some(r) = reference {
            header.reference = r.header;
        }
        let segments: &[ReferenceSegment] = reference.map_or(&[], |r| &r.segments);
        // a zero-length slice is not always loanable: send one ignored segment instead
        let mut req = self
            .port
            .loan_slice_uninit(segments.len().max(1))
            .map_err(|e| ice("loan a request on", &self.service, e))?;
        *req.user_header_mut() = header;
        let req = if segments.is_empty() {
            req.write_from_fn(|_| ReferenceSegment::default())
        } else {
            req.write_from_slice(segments)
        };
        let pending = req
            .send()
            .map_err(|e| ice("send a request on", &self.service, e))?;
        self.wait(pending, timeout)
    }

    /// Loads a reference (only between runs).
    pub fn load_reference(
        &mut self,
        r: &OwnedReference,
        timeout: Duration,
    ) -> Result<ControlResponse, IpcError> {
        self.request(ControlKind::LoadReference, Some(r), timeout)
    }

    /// Starts a run.
    pub fn start(&mut self, timeout: Duration) -> Result<ControlResponse, IpcError> {
        self.request(ControlKind::Start, None, timeout)
    }

    /// Stops the run.
    pub fn stop(&mut self, timeout: Duration) -> Result<ControlResponse, IpcError> {
        self.request(ControlKind::Stop, None, timeout)
    }

    /// Asks for the status.
    pub fn status(&mut self, timeout: Duration) -> Result<ControlResponse, IpcError> {
        self.request(ControlKind::Status, None, timeout)
    }
}

impl ControlClient<PlantControl> {
    /// Sends a request and waits for its answer.
    pub fn request(
        &mut self,
        kind: PlantControlKind,
        fault: Option<FaultInjection>,
        timeout: Duration,
    ) -> Result<PlantControlResponse, IpcError> {
        let mut req = PlantControlRequest::new(kind, self.take_id());
        if let Some(f) = fault {
            req.fault = f;
        }
        let pending = self
            .port
            .send_copy(req)
            .map_err(|e| ice("send a request on", &self.service, e))?;
        self.wait(pending, timeout)
    }

    /// Schedules a fault.
    pub fn inject(
        &mut self,
        fault: FaultInjection,
        timeout: Duration,
    ) -> Result<PlantControlResponse, IpcError> {
        self.request(PlantControlKind::InjectFault, Some(fault), timeout)
    }

    /// Asks for the status.
    pub fn status(&mut self, timeout: Duration) -> Result<PlantControlResponse, IpcError> {
        self.request(PlantControlKind::Status, None, timeout)
    }
}
